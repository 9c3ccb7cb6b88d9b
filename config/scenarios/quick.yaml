# A short sweep for tests and smoke runs: 0, p_max/2, p_max per muscle, 0.8 s each.
name: quick
one_at_a_time: {steps: 2, hold: 0.8}
