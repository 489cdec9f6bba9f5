"""fsactors.sim."""
