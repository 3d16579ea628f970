"""The region the CoM can reach: reference region, border tracing and measures (SPEC 5)."""
