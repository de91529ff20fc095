"""Success/failure tables, comparisons and audit reviews."""
