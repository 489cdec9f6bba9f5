"""fsactors.perception."""
