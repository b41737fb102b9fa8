"""Simulated environments the toolkit packages itself (one subpackage per simulator)."""
