"""Monte Carlo campaigns: a validated campaign file, its flights (each with its own seed), the
executors that fly them (local processes, a Dask cluster), the Parquet results and summaries."""
