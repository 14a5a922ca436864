"""Hand coding: label streams, coder files (the replay page's JSON and ELAN), one-to-one matching,
precision, recall, F1 and Cohen's kappa, and the `labels` commands."""

from __future__ import annotations

import json

import numpy as np
import pympi
import pytest

from teleop_drake.cli import main
from teleop_drake.study.data.labels.agreement import (
    AUTO,
    Trial,
    agreement,
    compare,
    format_agreement,
    match,
)
from teleop_drake.study.data.labels.codes import FAMILIES, automatic_labels, label_codes
from teleop_drake.study.data.labels.files import (
    LabelsError,
    coder_path,
    read_coder_file,
    write_coder_json,
    write_eaf,
)
from teleop_drake.study.data.review import export_labels
from teleop_drake.study.data.trial_log import TrialLogWriter, encode_events, read_trial_log

EVENTS = [
    {"t": 0.5, "code": "suggestion", "block": "blue_1"},
    {"t": 1.0, "code": "assist_on"},
    {"t": 2.0, "code": "erair"},
    {"t": 2.5, "code": "assist_off"},
    {"t": 2.55, "code": "suggestion", "block": "blue_2"},
    {"t": 4.0, "code": "pickt", "block": "blue_1", "height": 0.01},
    {"t": 6.0, "code": "release", "block": "blue_1"},
    {"t": 7.5, "code": "place", "block": "blue_1"},
    {"t": 7.5, "code": "blue1"},
    {"t": 9.0, "code": "picko", "block": "grey_3"},
    {"t": 10.0, "code": "drop", "block": "grey_3", "erbut": True},
    {"t": 11.0, "code": "pickt", "block": "blue_2"},
    {"t": 12.0, "code": "erpop", "block": "blue_2"},
    {"t": 14.0, "code": "pickt", "block": "blue_2"},
    {"t": 15.5, "code": "release", "block": "blue_2"},
    {"t": 16.0, "code": "erpmi", "block": "blue_2"},
    {"t": 18.0, "code": "erkno", "block": "blue_1"},
    {"t": 19.95, "code": "timeout"},
]


def write_log(path, events=EVENTS, duration=19.95, period=0.05):
    """A trial log with a row every `period` up to `duration`, each event in the row at its t."""
    by_row: dict[int, list] = {}
    for event in events:
        by_row.setdefault(round(event["t"] / period), []).append(event)
    with TrialLogWriter(path, {"participant": "7", "condition": "exp"}) as writer:
        for i in range(round(duration / period) + 1):
            writer.write_row({"t": i * period, "q": np.zeros(9),
                              "events": encode_events(by_row.get(i, []))})
    return path


@pytest.fixture
def log_path(tmp_path):
    return write_log(tmp_path / "p7_1-trial_exp_c1.arrows")


def test_a_drop_flagged_erbut_is_two_labels(log_path):
    assert label_codes({"code": "drop", "erbut": True}) == ["drop", "erbut"]
    assert label_codes({"code": "drop", "erbut": False}) == ["drop"]
    labels = automatic_labels(read_trial_log(log_path))
    assert len(labels) == len(EVENTS) + 1
    assert [e["code"] for e in labels if e["t"] == 10.0] == ["drop", "erbut"]
    assert [e["code"] for e in labels if e["t"] == 7.5] == ["place", "blue1"]  # FAMILIES order
    assert all(set(e) == {"t", "code"} for e in labels)


def test_elan_export_has_a_tier_per_family_and_reads_back(log_path, tmp_path):
    out = export_labels(str(log_path), str(tmp_path / "trial.eaf"))
    eaf = pympi.Elan.Eaf(str(out))
    assert sorted(eaf.get_tier_names()) == sorted(FAMILIES)
    assert dict(eaf.get_properties())["teleop_drake_log"] == log_path.name
    place = sorted(eaf.get_annotation_data_for_tier("place"))
    assert place[0] == (6000, 6100, "release")
    assert (10000, 10100, "drop erbut") in place  # one time, one annotation
    assert (2500, 2550, "assist_off") in eaf.get_annotation_data_for_tier("assist")  # cut short by
    # the next one: a tier holds no overlapping annotations
    assert sorted(eaf.get_annotation_data_for_tier("tower"))[0] == (7500, 7600, "blue1")
    back = read_coder_file(out)
    assert back == automatic_labels(read_trial_log(log_path))


def test_an_unchanged_export_agrees_fully(log_path, tmp_path):
    out = export_labels(str(log_path), str(tmp_path / "trial.eaf"))
    (c,) = agreement([log_path], [str(out)])
    assert c.reference == "trial.eaf" and c.other == AUTO  # a file goes by its name
    assert c.codes and all(s.f1 == 1.0 and s.precision == s.recall == 1.0 for s in c.codes.values())
    assert set(c.codes) == {code for e in EVENTS for code in label_codes(e)}
    assert all(kappa == 1.0 for kappa, _ in c.kappa.values() if kappa is not None)
    assert c.kappa["pick"] == (1.0, 20)  # 19.95 s in 1 s bins
    assert c.disagreements == []


def edited_copy(eaf_path, out_path, edits):
    """`eaf_path` with the annotations (tier, start ms) -> (new start ms, new value), as a coder
    would change them in ELAN."""
    eaf = pympi.Elan.Eaf(str(eaf_path))
    for (tier, start), (new_start, value) in edits.items():
        (end,) = [a[1] for a in eaf.get_annotation_data_for_tier(tier) if a[0] == start]
        eaf.remove_annotation(tier, start)
        eaf.add_annotation(tier, new_start, new_start + end - start, value)
    eaf.to_file(str(out_path))
    return out_path


def test_two_changed_events_are_exactly_two_disagreements(log_path, tmp_path):
    exported = export_labels(str(log_path), str(tmp_path / "trial.eaf"))
    # The second pickt moved 1.5 s (beyond the 1 s tolerance); the erpop relabelled ercon.
    coder = edited_copy(exported, tmp_path / "coded.eaf",
                        {("pick", 11000): (12500, "pickt"), ("pick", 12000): (12000, "ercon")})
    (c,) = agreement([log_path], [str(coder)])
    below = {code: s for code, s in c.codes.items() if s.f1 != 1.0}
    assert set(below) == {"pickt", "erpop", "ercon"}
    assert (below["pickt"].reference, below["pickt"].other, below["pickt"].matched) == (3, 3, 2)
    assert below["erpop"].recall is None and below["erpop"].precision == 0.0  # the coder has none
    assert below["ercon"].recall == 0.0 and below["ercon"].precision is None
    kinds = [(d.kind, d.reference["code"], d.other["code"]) for d in c.disagreements]
    assert kinds == [("moved", "pickt", "pickt"), ("relabelled", "ercon", "erpop")]  # by time
    moved = c.disagreements[0]
    assert (moved.reference["t"], moved.other["t"]) == (12.5, 11.0)
    text = format_agreement([c])
    assert "2 disagreement(s): 1 moved, 1 relabelled" in text
    assert "pickt at 12.50 s (" in text and "is at 11.00 s (auto), 1.50 s apart  [moved]" in text
    assert c.kappa["pick"][0] < 1.0 and c.kappa["place"][0] == 1.0


def test_matching_is_one_to_one_and_takes_the_most_pairs():
    # Nearest first would pair 0.9 with 0.5 and leave two unmatched; the assignment pairs both.
    assert sorted(match([0.0, 0.9], [0.5, 1.8], 1.0)) == [(0, 0), (1, 1)]
    assert match([0.0], [0.2, 0.3], 1.0) == [(0, 0)]  # one to one, the nearest
    assert match([0.0], [1.5], 1.0) == [] and match([], [1.0], 1.0) == []
    assert match([0.0], [1.0], 1.0) == [(0, 0)]  # within includes the tolerance itself


def test_kappa_over_time_bins_hand_checked():
    # 10 bins of 1 s. Reference: pickt in bins 0, 2, 4. Other: pickt at 0.97 (matched to 0.5, so
    # in bin 0 although its own time is in bin 0 too) and 2.5, an erair in bin 6.
    # Table (reference rows none/pickt, other columns none/pickt/erair): none: 6 0 1; pickt: 1 2 0.
    # p_o = 8/10; p_e = (7*7 + 3*2 + 0*1)/100 = 0.55; kappa = 0.25/0.45.
    reference = [{"t": t, "code": "pickt"} for t in (0.5, 2.5, 4.5)]
    other = [{"t": 0.97, "code": "pickt"}, {"t": 2.5, "code": "pickt"}, {"t": 6.5, "code": "erair"}]
    c = compare([Trial("x", 9.99, {"ref": reference, "oth": other})], "ref", "oth")
    assert c.kappa == {"pick": (pytest.approx(0.25 / 0.45), 10)}
    # A matched pair across a bin edge agrees: moved onto its partner's time before binning.
    c = compare([Trial("x", 9.99, {"ref": [{"t": 0.98, "code": "pickt"}],
                                   "oth": [{"t": 1.02, "code": "pickt"}]})], "ref", "oth")
    assert c.kappa["pick"] == (1.0, 10) and c.codes["pickt"].f1 == 1.0
    # One category only (nothing but "none" and one code everywhere alike): kappa is undefined.
    c = compare([Trial("x", 0.5, {"ref": reference[:1], "oth": reference[:1]})], "ref", "oth")
    assert c.kappa == {"pick": (None, 1)}


def test_coders_from_their_names_and_between_coders(log_path, tmp_path):
    auto = automatic_labels(read_trial_log(log_path))
    write_coder_json(coder_path(log_path, "anna"), log_path, "anna", auto)
    write_eaf(coder_path(log_path, "ben", ".eaf"), [e for e in auto if e["code"] != "erkno"])
    second = write_log(tmp_path / "p7_2-trial_con_c2.arrows", EVENTS[:5], duration=5.0)
    write_coder_json(coder_path(second, "anna"), second, "anna", automatic_labels(read_trial_log(second)))
    with pytest.raises(LabelsError, match="p7_2-trial_con_c2.coder-ben.json.*or.*coder-ben.eaf"):
        agreement([log_path, second], ["anna", "ben"])
    write_coder_json(coder_path(second, "ben"), second, "ben", automatic_labels(read_trial_log(second)))
    auto_anna, auto_ben, anna_ben = agreement([log_path, second], ["anna", "ben"])
    assert (auto_anna.reference, auto_anna.other, auto_anna.trials) == ("anna", AUTO, 2)
    assert auto_anna.codes["erair"].matched == 2 and auto_anna.disagreements == []
    assert (anna_ben.reference, anna_ben.other) == ("anna", "ben")
    assert [(d.kind, d.trial, d.reference["code"]) for d in anna_ben.disagreements] == [
        ("missed", log_path.name, "erkno")]
    assert auto_ben.codes["erkno"].precision == 0.0 and auto_ben.codes["erkno"].recall is None
    with pytest.raises(LabelsError, match="several logs"):
        agreement([log_path, second], [str(coder_path(log_path, "anna"))])


def test_coder_files_are_checked(log_path, tmp_path):
    path = tmp_path / "bad.json"
    write_coder_json(path, log_path, "anna", [{"t": 3.0, "code": "pikt"}])
    assert json.loads(path.read_text())["labels"] == [{"t": 3.0, "code": "pikt"}]
    with pytest.raises(LabelsError, match=r"unknown code 'pikt' \(a typo\?\)"):
        agreement([log_path], [str(path)])
    path.write_text(json.dumps({"format": "teleop_drake coder labels 1", "labels": [{"t": -1, "code": "x"}]}))
    with pytest.raises(LabelsError, match="label 0 has time -1"):
        read_coder_file(path)
    path.write_text("{}")
    with pytest.raises(LabelsError, match="not a coder file"):
        read_coder_file(path)
    eaf = tmp_path / "empty.eaf"
    write_eaf(eaf, [{"t": 1.0, "code": "pickt"}])
    doc = pympi.Elan.Eaf(str(eaf))
    doc.add_annotation("place", 3000, 3100, " ")
    doc.to_file(str(eaf))
    with pytest.raises(LabelsError, match="annotation at 3.000 s on tier 'place' is empty"):
        read_coder_file(eaf)
    with pytest.raises(LabelsError, match="letters, digits"):
        coder_path(log_path, "../anna")
    with pytest.raises(LabelsError, match="no coder given"):
        agreement([log_path], [])


@pytest.mark.integration
def test_labels_commands(log_path, tmp_path, capsys):
    out = tmp_path / "trial.eaf"
    assert main(["labels", "export", str(log_path), str(out)]) == 0
    assert main(["labels", "agree", str(log_path), "--coder", str(out), "--tolerance", "0.5"]) == 0
    text = capsys.readouterr().out
    assert "tolerance 0.5 s" in text and "0 disagreement(s)" in text
    header = text.splitlines()[1].split()
    assert header == ["code", "trial.eaf", "auto", "matched", "precision", "recall", "F1"]
    assert main(["labels", "export", str(log_path), str(tmp_path / "trial.txt")]) == 2
    assert main(["labels", "agree", str(log_path), "--coder", "nobody"]) == 2
    assert "no file of coder nobody" in capsys.readouterr().err


def test_codes_outside_the_families_go_to_an_other_tier(tmp_path):
    labels = [{"t": 1.0, "code": "pickt"}, {"t": 2.0, "code": "wobble"}]  # a newer detector's code
    eaf = pympi.Elan.Eaf(str(write_eaf(tmp_path / "x.eaf", labels)))
    assert eaf.get_annotation_data_for_tier("other") == [(2000, 2100, "wobble")]
    assert read_coder_file(tmp_path / "x.eaf", known={"pickt", "wobble"}) == labels
    c = compare([Trial("x", 3.0, {"a": labels, "b": labels})], "a", "b")
    assert list(c.kappa) == ["pick", "other"] and list(c.codes) == ["pickt", "wobble"]
