"""Questionnaire items, validation, the crash-safe answer store, the HTTP page (also in headless
Chromium) and the survey analysis."""

import json
import math
import re
import urllib.error
import urllib.request

import pytest
from http_json import post

from teleop_drake.study.analysis.survey import (
    pairwise_preferences,
    per_condition_scores,
    preference_counts,
    survey_report,
    tlx_workload,
)
from teleop_drake.study.questionnaires.items import (
    AFTER_CONDITION,
    END_OF_SESSION,
    ITEMS_BY_CODE,
    Answers,
    AnswerStore,
    load_answers,
    questionnaire_for,
    session_pages,
    validate,
)
from teleop_drake.study.questionnaires.page import QuestionnaireServer

SYSTEMS = {"exp": "System A", "con": "System B", "imp": "System C"}
CONDITION_WORD = re.compile(r"\b(con|imp|exp|CON|IMP|EXP)\b")


def get(url):
    with urllib.request.urlopen(url, timeout=5) as reply:
        return reply.read().decode()


def test_items_and_pages_follow_the_paper():
    assert ITEMS_BY_CODE["Q4"].text == "How successful were you in accomplishing what you were asked to do?"
    assert ITEMS_BY_CODE["EQ2"].text == ("Which system's suggestions made it easiest to do the task the "
                                         "way you wanted to?")
    con = questionnaire_for(AFTER_CONDITION, "System B", "con")
    exp = questionnaire_for(AFTER_CONDITION, "System A", "exp")
    assert [p.name for p in con] == ["tlx", "open"] and [p.name for p in exp] == ["tlx", "agreement", "open"]
    assert [i.code for i in exp[1].items] == ["Q7", "Q8", "Q9", "Q10"]
    end = questionnaire_for(END_OF_SESSION)
    assert [i.code for i in end[0].items] == ["EQ0", "EQ1", "EQ2", "EQ3", "EQ4", "EQ5"]
    assert len(session_pages(SYSTEMS)) == 3 + 2 + 3 + 1
    with pytest.raises(ValueError):
        questionnaire_for("later")


def test_validate_names_missing_and_out_of_range():
    tlx = questionnaire_for(AFTER_CONDITION, "System A", "exp")[0]
    answers = {"Q1": "3", "Q2": 4, "Q4": "9", "Q5": "x", "Q6": "7"}
    errors = validate(tlx, answers)
    assert any(e.startswith("Q3:") and "answer" in e for e in errors)
    assert any(e.startswith("Q4:") and "scale" in e for e in errors)
    assert any(e.startswith("Q5:") for e in errors) and len(errors) == 3
    open_page = questionnaire_for(AFTER_CONDITION, "System A", "exp")[2]
    assert validate(open_page, {}) == []  # open questions are optional
    end = questionnaire_for(END_OF_SESSION)[0]
    full = {f"EQ{i}": "System C" for i in range(5)}
    assert validate(end, full) == []
    assert validate(end, {**full, "EQ1": "exp"})[0].startswith("EQ1:")


# -- analysis --------------------------------------------------------------------------------

def make_answers(participant, per_condition, prefs):
    a = Answers(str(participant), {}, systems=dict(SYSTEMS))
    for condition, values in per_condition.items():
        for code, v in values.items():
            a.values[(AFTER_CONDITION, condition, code)] = str(v)
    for code, system in prefs.items():
        a.values[(END_OF_SESSION, "", code)] = system
    return a


def test_analysis_hand_checked():
    tlx = {"Q1": 5, "Q2": 3, "Q3": 4, "Q4": 6, "Q5": 5, "Q6": 2}
    # Q4 reversed: 8 - 6 = 2 -> (5 + 3 + 4 + 2 + 5 + 2) / 6 = 3.5
    assert tlx_workload(tlx) == pytest.approx(3.5)
    p1 = make_answers(1, {"exp": {**tlx, "Q7": 6, "Q8": 5, "Q9": 2, "Q10": 7},
                          "con": {**tlx, "Q4": 1}}, {"EQ1": "System A"})
    p2 = make_answers(2, {"exp": {**tlx, "Q7": 4, "Q8": 4, "Q9": 4, "Q10": 4}}, {"EQ1": "System C"})
    scores = per_condition_scores([p1, p2])
    assert scores["exp"]["composite"] == pytest.approx([6.0, 4.0])  # (6+5+7)/3, (4+4+4)/3
    assert scores["exp"]["understanding"] == [2.0, 4.0]
    assert scores["con"]["workload"] == pytest.approx([(5 + 3 + 4 + 7 + 5 + 2) / 6])
    assert preference_counts([p1, p2], "EQ1") == {"exp": 1, "imp": 1, "con": 0}

    # Exact binomial (scipy), by hand: 2 * (C(13,0) + C(13,1)) / 2^13 = 28 / 8192; 12 of 19:
    # 2 * sum_{k >= 12} C(19, k) / 2^19. Holm (statsmodels) over the three pairs: 3 p_min, ...
    rows = pairwise_preferences({"exp": 1, "con": 12, "imp": 12})
    assert rows[0]["p"] == pytest.approx(28 / 8192) and rows[2]["p"] == pytest.approx(1.0)
    assert rows[0]["p_holm"] == pytest.approx(3 * 28 / 8192)
    upper = sum(math.comb(19, k) for k in range(12, 20))  # 94184
    assert pairwise_preferences({"exp": 12, "con": 7, "imp": 0})[0]["p"] == pytest.approx(2 * upper / 2**19)
    assert pairwise_preferences({"exp": 0, "con": 0, "imp": 0})[0]["p"] == 1.0

    # The paper's EQ0 table: EXP 12, CON 1, IMP 7 -> p .010, .359, .141 and CI (64, 100).
    rows = pairwise_preferences({"exp": 12, "con": 1, "imp": 7})
    assert [(r["a"], r["b"]) for r in rows] == [("exp", "con"), ("exp", "imp"), ("con", "imp")]
    assert [round(r["p_holm"], 3) for r in rows] == [0.010, 0.359, 0.141]
    assert [round(r["percent"]) for r in rows] == [92, 63, 12]
    assert tuple(round(100 * x) for x in rows[0]["ci"]) == (64, 100)

    report = survey_report([p1, p2])
    assert "| EXP | 2 |" in report and "| EQ1 | EXP | CON | 1 | 0 |" in report
    assert "| EQ1 | 2 |" in report and "multinomial" in report
    assert "workload: no model" in report  # 3 answers of 2 participants
    # Four more participants rating CON about 1.8 points more loaded than EXP: the mixed model sees it.
    others = [make_answers(i, {"exp": {**tlx, "Q1": 1 + i % 3, "Q2": 1 + i % 2},
                               "con": {**tlx, "Q1": 6 + i % 3, "Q2": 5 + i % 4, "Q3": 7}}, {})
              for i in range(3, 7)]
    report = survey_report([p1, p2, *others])
    assert re.search(r"\| workload \| EXP - CON \| -1\.79 \[-2\.\d\d, -1\.\d\d\] \| 0\.000 \|", report)
    assert "composite: no model" in report  # asked in EXP and IMP only: here EXP alone


# -- store and server ------------------------------------------------------------------------

TLX_OK = {"Q1": "2", "Q2": "3", "Q3": "4", "Q4": "5", "Q5": "6", "Q6": "7"}


def test_submit_refused_with_missing_code_and_partial_answers_survive(tmp_path):
    path = tmp_path / "answers.arrows"
    pages = session_pages(SYSTEMS)
    store = AnswerStore(path, {"participant": 7, "system_names": SYSTEMS})
    with QuestionnaireServer(store, 7, pages) as server:
        url = server.url
        assert json.loads(get(url + "state")) == {"page": 0, "pages": 9, "done": False}
        html = get(url)
        assert "System A" in html and not CONDITION_WORD.search(html)
        status, reply = post(url + "save", {"Q1": "2", "Q3": "6"})
        assert status == 200
        html = get(url)  # a refresh
        assert re.search(r'name="Q3" value="6" checked', html)
        status, reply = post(url + "submit", {"Q1": "2", "Q3": "6"})
        assert status == 400 and "Q2" in reply["error"] and "Q4" in reply["error"]
        assert reply["missing"] == ["Q2", "Q4", "Q5", "Q6"]
        assert json.loads(get(url + "state"))["page"] == 0
    store._log._file.close()  # a crash: the file is left without its end-of-stream marker
    # A restart on the same file shows the saved answers.
    store2 = AnswerStore(path)
    with QuestionnaireServer(store2, 7, pages) as server:
        html = get(server.url)
        assert re.search(r'name="Q1" value="2" checked', html)
        assert re.search(r'name="Q3" value="6" checked', html)
        assert post(server.url + "submit", TLX_OK)[0] == 200
        assert json.loads(get(server.url + "state"))["page"] == 1
    store2.close()
    answers = load_answers(path)
    assert answers.participant == "7"
    assert answers.value(AFTER_CONDITION, "exp", "Q3") == "4"
    assert answers.final[(AFTER_CONDITION, "exp", "Q3")]
    assert (AFTER_CONDITION, "exp", "tlx") in answers.submitted
    # A third opening resumes at page 1.
    with AnswerStore(path) as store3:
        assert QuestionnaireServer(store3, 7, pages).state()["page"] == 1


def test_a_store_torn_mid_save_keeps_the_complete_saves_and_refuses_other_files(tmp_path):
    from teleop_drake.study.data.trial_log import TrialLogError, TrialLogWriter

    path = tmp_path / "answers.arrows"
    tlx = session_pages(SYSTEMS)[0]
    with AnswerStore(path, {"participant": 7}) as store:
        store.save(7, tlx, {"Q1": "2"}, final=False)
        store.save(7, tlx, {"Q1": "5", "Q2": "3"}, final=False)
    path.write_bytes(path.read_bytes()[:-40])  # killed while writing the second save
    with AnswerStore(path) as store:
        assert store.values(tlx) == {"Q1": "2"} and store.metadata["participant"] == 7
        store.save(7, tlx, TLX_OK, final=True)
    answers = load_answers(path)
    assert not answers.truncated and (AFTER_CONDITION, "exp", "tlx") in answers.submitted
    assert answers.value(AFTER_CONDITION, "exp", "Q1") == "2"
    trial = tmp_path / "trial.arrows"
    with TrialLogWriter(trial, {}) as log:
        log.write_row({"t": 0.0, "x": 1.0})
    with pytest.raises(TrialLogError, match=f"{trial} cannot be appended to.*lacks \\['participant'"):
        AnswerStore(trial)


def test_browser_fills_and_submits(tmp_path, chromium):
    import browser

    path = tmp_path / "answers.arrows"
    # Only the end-of-session page and one condition's TLX, to keep it short.
    pages = questionnaire_for(AFTER_CONDITION, "System C", "imp")[:1] + questionnaire_for(END_OF_SESSION)
    with AnswerStore(path, {"participant": 3}) as store, QuestionnaireServer(store, 3, pages) as server:
        with browser.open_page(server.url, width=900, height=700, timeout_s=30, chromium=chromium) as tab:
            assert tab.evaluate("document.querySelector('.system').textContent") == "System C"
            assert not CONDITION_WORD.search(tab.evaluate("document.documentElement.outerHTML"))
            # Submitting with Q6 missing shows a message naming it.
            tab.evaluate("""(() => { for (const [c, v] of [['Q1','1'],['Q2','2'],['Q3','3'],['Q4','4'],
                ['Q5','5']]) document.querySelector(`input[name=${c}][value="${v}"]`).click(); })()""")
            reply = tab.evaluate("window.submitPage()")
            assert reply["missing"] == ["Q6"]
            assert "Q6" in tab.evaluate("document.getElementById('errors').textContent")
            tab.evaluate("document.querySelector('input[name=Q6][value=\"7\"]').click()")
            tab.evaluate("document.getElementById('submit').click()")
            deadline_ok = False
            for _ in range(100):
                tab.wait(0.05)
                if server.state()["page"] == 1 and tab.evaluate(
                        "document.readyState === 'complete' && !!document.querySelector('input[name=EQ0]')"):
                    deadline_ok = True
                    break
            assert deadline_ok
            html = tab.evaluate("document.documentElement.outerHTML")
            assert all(s in html for s in ("System A", "System B", "System C"))
            assert not CONDITION_WORD.search(html)
            tab.evaluate("""(() => { for (let i = 0; i < 5; i++)
                document.querySelector(`input[name=EQ${i}][value="System A"]`).click();
                document.querySelector('textarea[name=EQ5]').value = 'it felt direct';
                document.getElementById('submit').click(); })()""")
            assert server.wait_done(10)
    answers = load_answers(path)
    assert {code: answers.value(AFTER_CONDITION, "imp", code) for code in TLX_OK} == {
        "Q1": "1", "Q2": "2", "Q3": "3", "Q4": "4", "Q5": "5", "Q6": "7"}
    assert answers.value(END_OF_SESSION, "", "EQ3") == "System A"
    assert answers.value(END_OF_SESSION, "", "EQ5") == "it felt direct"
    assert answers.submitted == {(AFTER_CONDITION, "imp", "tlx"), (END_OF_SESSION, "", "preferences")}
    assert answers.systems == {"imp": "System C"}


def test_the_session_runner_waits_for_the_questionnaire_and_skips_it_once_done(tmp_path):
    """`teleop-drake study` calls study_session.ask after each condition: it serves the pages and returns
    only when all are submitted; asked again (a resumed session), it returns at once."""
    import socket
    import threading
    import time

    from teleop_drake.study.runtime.study_session import ask

    with socket.socket() as s:
        s.bind(("localhost", 0))
        port = s.getsockname()[1]
    store = AnswerStore(tmp_path / "answers.arrows", {"participant": 3})
    done = threading.Event()
    runner = threading.Thread(target=lambda: (ask(store, 3, AFTER_CONDITION, port, "System B",
                                                  "con"), done.set()), daemon=True)
    runner.start()
    url = f"http://localhost:{port}/"
    deadline = time.monotonic() + 10
    while True:  # the server comes up in the runner's thread
        try:
            get(url)
            break
        except OSError:
            assert time.monotonic() < deadline
            time.sleep(0.05)
    assert not done.is_set()
    assert post(url + "submit", TLX_OK)[0] == 200  # the TLX page; then the open questions
    assert post(url + "submit", {})[0] == 200
    assert done.wait(5)
    started = time.monotonic()
    ask(store, 3, AFTER_CONDITION, port, "System B", "con")
    assert time.monotonic() - started < 2
    store.close()
    assert load_answers(tmp_path / "answers.arrows").value(AFTER_CONDITION, "con", "Q1") == "2"


def test_metrics_of_a_session_directory_leave_the_answers_file_out(tmp_path):
    from teleop_drake.study.data.metrics import metrics_for_logs
    from teleop_drake.study.data.trial_log import TrialLogWriter, encode_events

    with TrialLogWriter(tmp_path / "p3_1-trial_exp_c1.arrows", {"condition": "exp"}) as log:
        log.write_row({"t": 0.05, "events": encode_events([{"t": 0.05, "code": "erair"}])})
    store = AnswerStore(tmp_path / "p3_questionnaires.arrows", {"participant": 3})
    store.close()
    (row,) = metrics_for_logs([tmp_path])
    assert row["condition"] == "exp" and row["pick_failures"] == 1


def test_analyze_adds_the_questionnaires_to_the_report(tmp_path):
    from teleop_drake.study.analysis.report import main
    from teleop_drake.study.data.trial_log import TrialLogWriter, encode_events

    for condition in ("con", "imp", "exp"):
        with TrialLogWriter(tmp_path / f"p3_1-trial_{condition}_c1.arrows",
                            {"condition": condition, "participant": "3"}) as log:
            log.write_row({"t": 1.0, "events": encode_events([{"t": 0.5, "code": "erair"}])})
    store = AnswerStore(tmp_path / "p3_questionnaires.arrows",
                        {"participant": 3, "system_names": SYSTEMS})
    for page in questionnaire_for(AFTER_CONDITION, "System A", "exp")[:1]:
        store.save(3, page, TLX_OK, final=True)
    store.close()
    assert main([str(tmp_path), "--n-boot", "20"]) == 0
    report = (tmp_path / "analysis" / "report.md").read_text()
    assert "## Questionnaires" in report and "workload" in report
