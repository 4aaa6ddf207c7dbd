"""bakefarm: height-slice indirect lighting bakes for game zones."""

__version__ = "0.1.0"
