"""Time integration (diffrax) and termination events."""
