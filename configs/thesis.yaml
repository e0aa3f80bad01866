# The thesis' example parameters (GenMOS chapter, "Example Configuration Parameters"
# and "Evaluation in Simulation"): a 32^3 octree at 0.1 m, a 3.2 x 3.2 x 2.4 m region,
# a 60 deg camera seeing 0.2-2.0 m, 10 view positions at least 0.4 m apart, POUCT.
# Frames: world, meters, z up.
search_region:
  octree_size: 32            # 32^3 cells (thesis); a power of two
  res: 0.1                   # 0.1 m cells: 32 x 0.1 = 3.2 m covers the region's longest side
  region_size: [3.2, 3.2, 2.4]   # w, l, h of the search box, m (thesis)
  center: null               # null = the camera position at the first UpdateSearchRegion
  prior_from_occupancy: true # thesis: occupancy-based prior raises belief near surfaces
  occupancy_fill_height: false   # keep the space under tables searchable
  inflation: 0.1             # view positions stay 0.1 m clear of obstacles
objects:
  - {id: obj_a, size: 0.126}   # cube edges of the thesis' simulated targets, m
  - {id: obj_b, size: 0.126}
detectors:                   # same camera for every object (it is one camera)
  obj_a: {fov_deg: 60, aspect: 1.0, near: 0.2, far: 2.0, true_positive: 0.9, false_positive: 0.0}
  obj_b: {fov_deg: 60, aspect: 1.0, near: 0.2, far: 2.0, true_positive: 0.9, false_positive: 0.0}
view_graph:
  num_nodes: 10              # thesis: 10 view positions
  sep: 0.4                   # thesis: 0.4 m minimum separation
  resample_threshold: 0.4    # resample once the nodes cover < 40% of the belief mass
reward:
  r_find_correct: 100        # thesis rewards
  r_find_wrong: -100
  step_cost: 1
  cost_per_s: 1              # Move cost per second of motion
motion:                      # the simulator's default speeds (genmos sim)
  linear_speed: 1.0
  angular_speed: 0.87
planner:
  type: pouct                # the thesis' planner
  num_sims: 200              # > 0 overrides planning_time
  max_depth: 10
  discount: 0.95
  exploration_const: 100     # on the scale of the Find reward
seed: 0
