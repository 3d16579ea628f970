"""The methods that solve one step of the driver: pseudo-inverse, CIC, Newton, QP."""
