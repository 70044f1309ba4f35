"""Survey uploads in: decoding (in a worker process), limits and the site grid."""
