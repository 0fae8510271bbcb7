"""Built-in inter-task mapping files (data, one TOML file per task pair)."""
