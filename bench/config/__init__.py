"""Validated configuration files: station, plan, rate-table map and unit profile."""
