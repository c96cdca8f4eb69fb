# Three boxes, the stack-8 policy (three_boxes_stack8.yaml) with a curriculum: half of the training
# layouts put a wrong box on the straight walk to the goal (about 20% do as they come), the
# layouts the shipped policy fails most. Validation and reports play layouts as they come.
#   edgenav navigate train --config nav/variants/three_boxes_stack8_blocked.yaml --out runs/nav/three_boxes_stack8_blocked
base: three_boxes_stack8.yaml
total_timesteps: 1000000
env:
  blocked_fraction: 0.5
