"""Artificial viscosity models, one module each (registered in hydro/base.py): ``none``,
``tess`` (a viscous pressure per compressing tetrahedron), ``edge`` (pairwise along Delaunay
edges), ``sph`` (Monaghan 1992 on the SPH pairs); switch.py is the Cullen & Dehnen (2010)-type
switch of the switched models."""
