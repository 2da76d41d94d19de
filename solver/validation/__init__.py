"""Validation runs of the solver against exact or reference results (see docs/validation.md)."""
