"""HTML rendering of result folders."""
