"""Gain tuning by particle swarm optimisation on the batch simulator (``quad-tune``)."""
