"""Simulation backends (they own the state and step it), scenarios and headless runs."""

from control.compiled import use_source_keyed_cache

use_source_keyed_cache()  # before any compiled function is defined
