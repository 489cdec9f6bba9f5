"""fsactors.missions."""
