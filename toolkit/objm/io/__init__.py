"""Reading and writing bytes that can be trusted: atomic files, strict YAML, bounded image decoding, verified downloads, safe archive extraction, checksums."""
