"""The study at run time: the event detector, the trial recorder, the countdown, one trial,
the counterbalanced session plan and the `study` command's session (study_session.py), and the
batch runner of synthetic trials."""
