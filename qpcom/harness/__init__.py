"""The comparison harness: every method on every scenario, measured, tabulated."""
