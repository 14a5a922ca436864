"""The study at run time: the event detector, the trial recorder, the countdown, one trial, a
participant's session, and the batch runner of synthetic trials."""
