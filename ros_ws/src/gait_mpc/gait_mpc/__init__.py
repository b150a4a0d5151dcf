"""End-point nonlinear MPC (CasADi) standing in for the central nervous system, and its node."""
