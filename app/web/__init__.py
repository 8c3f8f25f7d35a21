"""The web edge: the FastAPI app (``app.create_app``), its routes, links, request models,
error bodies and scene pictures. Snapshots become JSON here."""
