"""The sufia command line (typer), one module per noun."""
