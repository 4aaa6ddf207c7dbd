"""Independent reference for the baker: the same scene and lighting in Mitsuba 3, and the
baker's own estimates at exact points (``bakefarm-worker points``).

- :mod:`.geometry`  glTF 2.0 / OBJ into per-material triangle soups (mean albedo, emission),
  read independently of the C++ loader.
- :mod:`.mitsuba_ref` those triangles and a job's lighting as a Mitsuba 3 scene; A(p) as pi
  times the mean radiance over uniform sphere directions through Mitsuba's path integrator.
- :mod:`.points` the baker's A(p) at points, with standard errors; job documents for scenes.
- :mod:`.compare` z-scores and bias between two sets of estimates.
- :mod:`.stability` the stability cases (a number and a bound each) for tests and the report.
- :mod:`.open_shell` an open-shell courtyard (proxy meshes with outward normals, not closed), its
  reachable points, and the references it is compared with (physical and the baker's conventions).
"""
