"""fsactors.hw."""
