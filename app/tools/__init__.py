"""Tools beside the app: the bench, the soak, and a headless viser client (the tests' and the bench's)."""
