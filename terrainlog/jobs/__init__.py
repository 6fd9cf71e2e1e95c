"""Jobs that read a pinned dataset version and write runs and models to the store."""
