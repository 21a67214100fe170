"""The batch engine: Dask, the rows, the output folders."""
