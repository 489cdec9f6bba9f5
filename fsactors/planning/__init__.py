"""fsactors.planning."""
