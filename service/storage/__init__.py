"""Storage of the design service: SQLAlchemy 2 ORM tables, engines and map blobs."""
