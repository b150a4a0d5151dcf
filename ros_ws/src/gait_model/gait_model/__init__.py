"""Planar 5-link biped: anthropometry and symbolic Lagrangian dynamics (CasADi)."""
