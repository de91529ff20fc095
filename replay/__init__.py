"""Exact, counterfactual and offline-perception replay of recorded trials."""
