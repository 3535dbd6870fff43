"""Transformation submanifolds (thesis Section 2.4.2, Tables 2.4 and 2.5)."""
