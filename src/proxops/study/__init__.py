"""Monte Carlo studies: validated specs, chunked crash-safe execution, a Parquet results store."""
