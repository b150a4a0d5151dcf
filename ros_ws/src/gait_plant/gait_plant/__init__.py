"""Multibody plant: integrates the 5-link model under MPC torques, and its node."""
