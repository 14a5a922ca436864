"""The user study: runtime/ (events, recorder, countdown, trial, session, batch runner), data/ (logs,
metrics, replay, labels), analysis/ (statistics, plots, reports), questionnaires/."""
