"""The `timbrel` commands: each takes a config object, runs the pipeline, writes its files."""
