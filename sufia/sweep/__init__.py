"""Sweeps: a grid of trials from a sweep file, run resumably on local processes or Ray (docs/sweeps.md)."""
