"""Stokes flow around the membrane: far fields and the boundary integral solve."""
