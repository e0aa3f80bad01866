version: 1
name: two-tables-miscalibrated
# Hard because: the agent's detector model is wrong. The simulated detector sees a visible
# target only 7 looks in 10 and reports a false one 2% of looks, while the agent believes
# 0.95 and 0: it rules out cells too quickly after a miss and trusts false detections.
# Geometry and placement as scenes/two-tables.yaml.
extends: two-tables.yaml
detector: {true_positive: 0.7, false_positive: 0.02, boxes: true, occlusion: true}
agent_detector: {true_positive: 0.95, false_positive: 0.0}
