"""Replay of timbrel runs and datasets in the rerun viewer (built on `pipeline`)."""
