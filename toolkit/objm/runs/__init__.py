"""Run directories: their files, the lock, verified resume, sharding and provenance."""
