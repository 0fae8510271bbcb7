"""Running agents on tasks: the trial runner, the paper's experiments, benchmarks."""
