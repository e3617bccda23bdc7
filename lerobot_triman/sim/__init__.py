"""Simulated parts: what lets the plugin run and be tested without hardware."""
