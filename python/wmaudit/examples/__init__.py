"""Small, importable examples referenced by the README (importable, so their factories pickle for
bank generation with several workers)."""
