"""fsactors.dashboard: the health dashboard (HTTP page and ``/api/health``) and its views."""
