"""A term's batch: export names, scores across regrades, failures, similarity."""
