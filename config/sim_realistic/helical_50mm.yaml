# Overlay of config/sim_realistic.yaml for the helical arm (bringup applies it after that file):
# the settings with one value per muscle.
/**/camera_sim:
  ros__parameters:
    # Muscles cut and clamped by hand are not all alike: free lengths up to 1 % off (nominal).
    truth_length_scatter: [0.01, -0.008, 0.005]   # relative, per muscle (m1, m2, m3)
