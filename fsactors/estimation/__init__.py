"""fsactors.estimation."""
