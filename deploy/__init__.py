"""Launch and deployment: the ``tfa`` command line, scenarios, Zenoh profiles and recordings."""
