"""The HTTP routes of the design service, one module per resource."""
