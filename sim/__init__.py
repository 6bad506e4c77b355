"""Simulation backends (they own the state and step it), scenarios and headless runs."""
