"""Experiment drivers: python -m experiments.<name> CONFIG.yaml (thin layers over sensorcal_jax)."""
