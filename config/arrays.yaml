# 2D arrays on the default stack and grid, solved and tabled on their lattice (issue 15's first
# steps; not tuned yet): `make run CONFIG=config/arrays.yaml` writes results/arrays/ and
# logs/arrays/. Everything not given here is the default run's (config/config.yaml); the
# designs, studies and chains given replace the default ones.
run:
  name: arrays

designs:
  plaquette:                  # 2x2, pitch 105 nm, 60 nm bars (+ 15 nm width < the pitch)
    kind: array
    shape: [2, 2]
    barrier_length_nm: 60.0
    grid: {spacing_nm: 5.0, size_nm: [400.0, 400.0]}   # square, centred: C4 holds
    lattice_table:            # plungers from 1.2 V (equalised), outer bars -2 V, bond bars swept
      voltages_V: {BH0_0: -2.0, P0_0: 1.2, BH0_1: 0.55, P0_1: 1.2, BH0_2: -2.0, BH1_0: -2.0,
                   P1_0: 1.2, BH1_1: 0.55, P1_1: 1.2, BH1_2: -2.0, BV0_0: -2.0, BV0_1: -2.0,
                   BV1_0: 0.55, BV1_1: 0.55, BV2_0: -2.0, BV2_1: -2.0}
      barrier_V: [0.3, 0.35, 0.4, 0.45, 0.5, 0.55]
  array3x3:                   # 3x3, the same gates: what a larger array costs
    kind: array
    shape: [3, 3]
    barrier_length_nm: 60.0
    grid: {spacing_nm: 5.0, size_nm: [500.0, 500.0]}
    lattice_table:
      voltages_V: {BH0_0: -2.0, P0_0: 1.2, BH0_1: 0.55, P0_1: 1.2, BH0_2: 0.55, P0_2: 1.2,
                   BH0_3: -2.0, BH1_0: -2.0, P1_0: 1.2, BH1_1: 0.55, P1_1: 1.2, BH1_2: 0.55,
                   P1_2: 1.2, BH1_3: -2.0, BH2_0: -2.0, P2_0: 1.2, BH2_1: 0.55, P2_1: 1.2,
                   BH2_2: 0.55, P2_2: 1.2, BH2_3: -2.0, BV0_0: -2.0, BV0_1: -2.0, BV0_2: -2.0,
                   BV1_0: 0.55, BV1_1: 0.55, BV1_2: 0.55, BV2_0: 0.55, BV2_1: 0.55, BV2_2: 0.55,
                   BV3_0: -2.0, BV3_1: -2.0, BV3_2: -2.0}
      barrier_V: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6]   # the plungers' correction continues

bo:
  studies: {}
chains: {}
