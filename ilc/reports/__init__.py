"""Reports: the one renderer, run figures, the paper reproduction and the analysis report."""

from .render import Document, fmt

__all__ = ["Document", "fmt"]
