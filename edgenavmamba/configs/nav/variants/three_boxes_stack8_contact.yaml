# Three boxes under contact rules (a wrong box ends the episode only when touched, not at the
# reach radius); otherwise the stack8 variant. The task-rules row.
#   edgenav navigate train --config nav/variants/three_boxes_stack8_contact.yaml
base: three_boxes_stack8.yaml
total_timesteps: 800000
env:
  wrong_box_ends: contact
