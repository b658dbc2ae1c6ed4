"""Bundled approach scripts and sample recordings."""
