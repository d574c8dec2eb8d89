"""Stage 2a: print files (STL, 3MF, STEP), printability checks and the manifest of a design."""
