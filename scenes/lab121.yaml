version: 1
name: lab121
# Hard because: nothing much - a real lidar map (Spot GraphNav points) with the original
# experiments' 30 recorded placements, a perfect detector and occlusion ignored; it is the
# reference the thesis' table used. The map stays outside the repository: this file extends
# $GENMOS_DATA/lab121/scene.yaml (default ../shared/data next to the repository) and the suite
# skips it when that file is absent.
extends: $GENMOS_DATA/lab121/scene.yaml
