# The sweep of the sample bags in bags/: one muscle at a time, 0 to p_max in 4 steps, 1 s each.
name: sample_sweep
one_at_a_time: {steps: 4, hold: 1.0}
