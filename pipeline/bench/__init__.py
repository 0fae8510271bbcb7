"""`timbrel bench`: our speed next to a baseline measured in the same process (see `table.py`)."""
