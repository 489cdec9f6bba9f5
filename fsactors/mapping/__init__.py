"""fsactors.mapping."""
