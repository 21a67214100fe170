"""The names a scenario and the command line choose among (no heavy imports: the CLI's
--help and argument checks read them before Drake is loaded)."""

ACTUATORS = ("paper", "clipped", "ideal")
NOISE_KINDS = ("none", "white")
JOINT_FRICTION_KINDS = ("none", "identified")
# s: tune launches no batch past it (step 9 included); the whole tune on the Panda within 10 min
TUNE_TIME_LIMIT_S = 420.0
