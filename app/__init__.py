"""blindgrasp's command line and web app."""
