"""The paper's studies (Section 5): Poincaré sections, bifurcation diagrams, basins, Fig. 8."""
