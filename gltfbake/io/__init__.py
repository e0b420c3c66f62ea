"""Output plumbing: atomic transactions, regular files, safe names, zip streaming, PNG."""
