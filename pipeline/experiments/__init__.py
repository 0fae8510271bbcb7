"""The trial runner and the paper's experiments: conditions, resumable trials, local and Ray backends."""
