"""Simulators: range networks (Ch.6)."""
from .range_network import simulate_range_network

__all__ = ["simulate_range_network"]
