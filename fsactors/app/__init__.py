"""fsactors.app: the mission app behind ``fsactors start``: the pre-flight checks of a run's
inputs (``preflight``), the run itself with its monitor and report (``mission_run``), the
report's plot (``report_plot``) and the end-of-run summary (``run_summary``); and the CLI's
help layout (``help_format``) and ``fsactors track`` commands (``track_commands``)."""
