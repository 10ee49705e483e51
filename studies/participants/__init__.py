"""`howwhy serve`: the study server for human participants (the ASGI app, its database, pages).

``app.create_app`` builds the application: one router per study (``openlock``, ``scout``,
``trust``), the admin routes, and the participant pages shipped in ``static/``. ``database``
holds the SQLite store (WAL mode, a ``schema_version`` table); ``export`` turns it into the
files the toolkit's analyses read.
"""
