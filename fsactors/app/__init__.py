"""fsactors.app: the mission app behind ``fsactors start``: the pre-flight checks of a run's
inputs (``preflight``), the run itself with its monitor and report (``mission_run``), and the
report's plot (``report_plot``)."""
