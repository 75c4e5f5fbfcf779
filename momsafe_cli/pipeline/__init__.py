"""Batch pipelines: a declarative study (TOML) run over subjects and sweep points, cached by
content hash, resumable, on a local process pool or a Dask cluster."""
