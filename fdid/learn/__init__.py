"""Training and export (the only part of fdid that imports torch)."""
