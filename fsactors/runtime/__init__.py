"""fsactors.runtime."""
