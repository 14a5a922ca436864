"""Statistics, plots and reports of a study's trials and questionnaires."""
