"""Figures of the paper (PNG), one module per figure family."""
