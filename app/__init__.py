"""blindgrasp's command line and web app."""

from control.compiled import use_source_keyed_cache

use_source_keyed_cache()  # before any compiled function is defined
