version: 1
name: two-tables-free
# Hard because: the targets float anywhere in free space (uniform placement, as the thesis
# placed them), not on a surface - under the tables, behind the board, in mid-air high up -
# so the occupancy prior (mass near surfaces) points the wrong way for most placements.
# Issue 9 measured POUCT with the occupancy prior finding both targets in only 6 of 10 trials here.
# Everything else is scenes/two-tables.yaml (geometry, camera, detector, budget).
extends: two-tables.yaml
objects:
  - {id: cup, size: 0.126, place: free}
  - {id: toy, size: 0.126, place: free}
