# An explicit sequence (gauge Pa; actuators not named stay at 0): two muscles together,
# for arms whose actuators are named m1, m2 (all shipped arms).
name: co_inflation
sequence:
  - {hold: 2.0, pressures: {m1: 100000.0, m2: 100000.0}}
  - {hold: 2.0, pressures: {m1: 250000.0, m2: 100000.0}}
  - {hold: 2.0, pressures: {m1: 380000.0, m2: 380000.0}}
  - {hold: 2.0, pressures: {}}
