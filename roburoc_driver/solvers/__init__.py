"""Optimisers the model, the controllers and the analyses use (contact-force distribution)."""
