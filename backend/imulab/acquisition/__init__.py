"""Acquisition: plans, the executor that runs them, its documents, and their storage."""
