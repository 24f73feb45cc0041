"""The bench as a service: REST API, catalog, authentication, run manager, live status."""
