"""dynsurf: compact, generative, interactively animatable characters from 4D capture."""

__version__ = "0.1.0"
