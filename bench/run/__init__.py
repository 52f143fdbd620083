"""The scripted bench run: sequencing, evaluation, checks, journal and resume."""
