"""On-disk datasets (Parquet) and their schemas."""
