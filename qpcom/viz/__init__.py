"""Drawing, figures and the interactive window (matplotlib, never pyplot's global state)."""
