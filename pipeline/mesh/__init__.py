"""Stages 1-2: parts (meshes and CAD files to one open sheet each) and boundary (the band
of triangles along every boundary), and the built-in example family."""
