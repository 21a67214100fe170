"""What the commands write: figures, tables, reports, time series."""
