"""Helpers shared by the test modules (no tests here): test modules import from ``support``,
never from each other.

- :mod:`.service`: the store under test (SQLite or PostgreSQL), a real ``chaincal serve``
  process, simulated bundles, zips, jobs, the CLI;
- :mod:`.accounts`: accounts and tokens written into a store, logged-in clients;
- :mod:`.durability`: noise images, request hammering, a small tmpfs;
- :mod:`.exports`: injection strings, the ROS 2 script runner, HALCON pose and camera files;
- :mod:`.studies`: the simulated Scene A and B study inputs (cached per test session);
- :mod:`.synth`: synthetic observations with exact answers; :mod:`.bombs`: decompression bombs;
  :mod:`.weak_view`: a capture image reduced to a corner block.
"""
