# The paper's experiment: inflate one muscle at a time from 0 to p_max in equal steps,
# holding each step (the regulator settles within ~1 s; the camera captures at 30 Hz).
name: sweep
one_at_a_time: {steps: 5, hold: 2.0}
