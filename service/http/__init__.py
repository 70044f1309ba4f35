"""The HTTP face of the service: the app, its routes and page, and the wire mapping."""
