"""The bodies of the `timbrel` commands, below the parser (`pipeline.cli`).

Each command's body is a `cmd_NAME(args)` (`runs.py`: learn, demo, experiment, reproduce;
`dataset.py`: record, inspect, convert, verify, export, import; `tasks.py`, `bench.py`,
`replay.py`, `summarize.py`), which reads the parsed arguments into a typed config where the
command has one (`learn.LearnConfig`, `record.RecordConfig`, ...), runs it and prints what it
wrote. They import what they run only when called, so that `timbrel --help` stays light.
"""
