# The paper's experiment (docs/model.md §4): GSF adaptive controller, noise-free.
# Any key left out keeps its default (bounded_force/scenario.py); a misspelt key fails.
q0_deg: [-10.0, 110.0, -75.0]
qdot0: [0.0, 0.0, 0.0]
x_d: [0.307, 0.658, -0.335]
f_d: [0.0, 5.0, -8.66]
t_final: 5.0
controller: gsf
actuators: paper
log_period: 0.001
plane:
  origin: [0.5, 0.35, -0.49]
  stiffness: 2000.0
