"""Drivers for the machines the bench controls: the north finder and the rate table."""
