"""Minari interop: `exporting.py` writes a timbrel dataset as Minari's, `importing.py` reads one back."""
