# Default run of the qdlib workflow (`make run`). Every key is validated against
# config/schema.yaml; keys left out take the schema's defaults. Units are in the key names.

seed: 0                       # base seed of every random step (sampling, SVM, BO)

material:                     # the 2DEG carriers
  effective_mass: 0.06        # m*/m_e (paper: 0.06)
  eps_r: 16.0                 # relative permittivity for carrier-carrier Coulomb (paper: 16)
  carrier: electron           # electron (q = -e) or hole (q = +e); V = q phi

heterostructure:              # layers from the top face of the Poisson box down
  layers:
    - {name: vacuum, thickness_nm: 30.0, eps_r: 1.0}    # above the device
    - {name: gates, thickness_nm: 10.0, eps_r: 10.0}    # metal gates embedded in eps 10
    - {name: spacer, thickness_nm: 30.0, eps_r: 10.0}   # between gates and 2DEG
    - {name: well, thickness_nm: 130.0, eps_r: 16.0}    # quantum well / substrate
  gate_layer: gates           # the layer the gates fill
  two_deg_depth_nm: 70.0      # 2DEG plane: the spacer/well interface (on a grid node)
  dz_nm: 2.0                  # vertical spacing; every layer gets whole cells

grid:                         # lateral grid, shared by all designs (Poisson: refined, below)
  spacing_nm: 5.0             # node spacing h (gate edges may fall anywhere in a cell)
  size_nm: [600.0, 400.0]     # box (Lx, Ly); whole multiples of spacing_nm
  centre_nm: [0.0, 0.0]       # box centre

poisson:
  rtol: 1.0e-8                # relative residual every gate's solve must reach
  max_iter: 200               # CG iteration cap; reaching it stops the run with an error
  workers: 2                  # gates solved in parallel processes
  lateral_refine: 2           # Poisson laterally at grid.spacing_nm / 2, kept at the grid's nodes
  richardson: true            # + h/2 and dz/2 solves near the dots, extrapolated to h, dz -> 0
  richardson_margin_nm: 80.0  # their patch reaches this far beyond the dot centres

labels:                       # tight-binding suitability of a sample (paper section II)
  n0: 6                       # number of lowest states N0
  p0: 0.05                    # threshold on p = p1 p2 (density within R of each dot)
  radius_nm: 50.0             # R
  mu_meV: -150.0              # chemical potential: E_N0 <= mu
  min_barrier_meV: 0.0        # strict label: saddle must exceed the higher minimum by this
  label: strict               # SVM label: strict, model (strict + valid N-site model), paper

trainset:
  n_samples: 50000            # uniform samples of the window voltages (paper: 5e4)
  n_shards: 8                 # parallel jobs; the samples do not depend on this
  bounds_V: [-2.0, 2.0]       # voltage box of every window gate (paper: [-2, 2] V)
  window_margin_nm: 120.0     # Schrodinger window beyond the outer dot centres

svm:                          # RBF SVC on standardised voltages, stratified CV
  test_fraction: 0.2          # held-out share
  C_grid: [10.0, 100.0, 1000.0, 10000.0]
  gamma_grid: [0.03, 0.1, 0.3, 1.0]
  class_weight_grid: [null, balanced]
  cv_folds: 3
  cv_max_samples: 10000       # CV on a stratified subsample of this size, then refit on all
  learning_curve_sizes: [1000, 3000, 10000, 40000]
  n_jobs: 2

hubbard:                      # Hubbard parameters (tables and BO)
  method: lcho                # lcho (paper's basis) or grid (full 2D reference)
  n_shell: 6                  # LCHO basis: oscillator shells n + m <= n_shell on every dot
  fd_order: 4                 # Laplacian stencil order of the matrix elements (paper: 2)
  coulomb: vegas              # vegas (paper) or fourier (deterministic)
  neval: 2000                 # vegas evaluations per iteration
  well_width_nm: 10.0         # z extent of the carrier in U (assumed 2DEG width)
  margin_nm: 120.0            # Schrodinger window beyond the outer dot centres
  min_projection_weight: 0.9  # every dot's s-orbital weight in the N lowest states

manybody:                     # many-body certificate on every card of up to 4 dots
  n_orbitals: 20              # grid orbitals of the full CI (converged: docs/design.md)
  max_determinants: 15000     # fewer orbitals where the CI would be larger (the plaquette: 16)
  n_levels: 8                 # device levels reported
  min_one_band_weight: 0.5    # a level below it is an orbital excitation
  max_residual_meV: 0.01      # the effective model's largest rms miss of the device's levels
  max_spin_miss: 0.1          # ... and of its spin levels, relative to their band

designs:                      # each name becomes results/{name}/
  model:                      # the paper's model gates: 2 plunger discs, 3 barrier bars
    kind: model
    n_dots: 2
    pitch_nm: 105.0           # nominal pitch a_nom (10 nm gaps plunger-barrier)
    plunger_diameter_nm: 70.0
    barrier_width_nm: 15.0    # along x
    barrier_length_nm: 120.0  # along y
    window_gates: [B0, P0, B1, P1, B2]   # the two-dot window (training set, SVM, BO)
    tables:                   # Hubbard tables (paper Fig. 3a, c)
      voltages_V: {B0: -2.0, P0: 1.2, B1: 0.72, P1: 1.2, B2: -2.0}
      pitches_nm: [90, 95, 100, 105, 110, 115, 120, 125, 130]
      barrier_gate: B1
      barrier_V: [0.3, 0.35, 0.4, 0.45, 0.5, 0.55, 0.6, 0.65, 0.7, 0.75, 0.8, 0.85, 0.9]
      barrier_pitches_nm: [95, 105, 115]
      convergence_barrier_V: [0.51, 0.555, 0.62, 0.73]   # |t| ~ 0.05, 0.1, 0.27, 0.97 meV
      variants:               # re-solved geometries beside the nominal one
        - {plunger_diameter_nm: 60.0}
        - {plunger_diameter_nm: 80.0}
        - {barrier_width_nm: 25.0}
      validation_pitches_nm: [95, 107.3, 116.2, 125]   # re-solved between the stack's
      # pitches (107.3, 116.2: gate edges off the Poisson nodes), against the pitch methods
  experimental:               # lithography-style image drawn for qdlib (not the paper's micrograph)
    kind: image
    image: config/designs/experimental.png
    legend: config/designs/experimental.yaml
    window_gates: [B0, P0, B1, P1, B2]
    fixed_voltages_V: {B3: -1.0, B4: -1.0, A0: 0.5, A1: 0.5, A2: 0.5, A3: 0.5}
    tables:                   # paper Fig. 3b, d
      voltages_V: {B0: -2.0, P0: 1.2, B1: 0.6, P1: 1.2, B2: -2.0}
      pitches_nm: [90, 95, 100, 104, 110, 115, 120, 125, 130]
      barrier_gate: B1
      barrier_V: [0.3, 0.35, 0.4, 0.45, 0.5, 0.55, 0.6, 0.65, 0.7, 0.75, 0.8]
      barrier_pitches_nm: [94, 104, 114]
  plaquette:                  # 2x2 array (qdlib.layouts.arrays), pitch 105 nm; tuned on its lattice
    kind: array
    shape: [2, 2]
    barrier_length_nm: 60.0   # + 15 nm width < the pitch: bars of rows and columns apart
    grid: {spacing_nm: 5.0, size_nm: [400.0, 400.0]}   # square, centred: C4 holds
    hubbard: {method: grid}   # the LCHO basis (n_shell 6) puts t 9 % low here (docs/design.md)
    lattice_table:            # the bond bars swept together, plungers equalised from 1.2 V;
      # the closing bars stay at -2 V here and in the study, which starts from these rows
      voltages_V: {BH0_0: -2.0, P0_0: 1.2, BH0_1: 0.55, P0_1: 1.2, BH0_2: -2.0, BH1_0: -2.0,
                   P1_0: 1.2, BH1_1: 0.55, P1_1: 1.2, BH1_2: -2.0, BV0_0: -2.0, BV0_1: -2.0,
                   BV1_0: 0.55, BV1_1: 0.55, BV2_0: -2.0, BV2_1: -2.0}
      barrier_V: [0.3, 0.35, 0.4, 0.45, 0.5, 0.55]

bo:                           # Bayesian optimisation (Optuna GPSampler), paper section IV
  n_trials: 200               # per study at most; a study stops once it meets all its targets
  tolerance: 0.01             # |t/t~ - 1| on target, for studies that give no tolerance
  pitch_bounds_nm: [90.0, 130.0]   # dot pitch a
  pitch_method: replaced      # gates re-placed at a (Poisson every 10 nm, splined); paper: translation
  pitch_spacing_nm: 10.0
  n_startup_trials: 10        # start-up trials before the GP
  warm_start_trials: 10       # ...taken from accepted training samples (0: uniform, paper)
  warm_start_fraction: 0.1    # ...among the 10 % with the lowest tunnel barrier (1: any)
  penalty_slope: 0.5          # rejected X: log10(2) (1 + s ln(1 - decision)); 0: paper's constant
  loss: hubbard               # t term + U term, capped below the penalty (paper: Eq. 5 alone)
  equalise_tol_meV: 0.001     # plungers corrected (virtual gates) to equal on-site energies
  storage: null               # null: SQLite per study in results/{design}/bo/; or an RDB URL
  studies:                    # each runs per mode and seed: results/{design}/bo/{name}-{mode}-s{seed}
    # Targets on the whole model: |t| within tolerance (bo.tolerance unless given), U within
    # U_tolerance, on-site energies within detuning_tolerance_meV of each other. The model
    # studies aim at the effective one-band model of the device's many-body levels
    # (target_model: effective). U~ = 7.6 meV: the effective U where the card's U is 9 meV
    # at |t| = 0.8 meV and a = 105 nm (results/model/manybody_vs_barrier.nc: 7.65 meV there,
    # 7.1-8.2 meV at |t| ~ 0.8 meV over a = 95-115 nm; docs/design.md).
    model: {design: model, t_target_meV: 0.8, U_target_meV: 7.6, U_tolerance: 0.02,
            detuning_tolerance_meV: 0.05, target_model: effective,
            modes: [penalty, constraint], seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]}
    modelTPE: {design: model, t_target_meV: 0.8, U_target_meV: 7.6, U_tolerance: 0.02,
               detuning_tolerance_meV: 0.05, target_model: effective, sampler: tpe,
               baseline: true, seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]}   # `make baselines` only
    modelRandom: {design: model, t_target_meV: 0.8, U_target_meV: 7.6, U_tolerance: 0.02,
                  detuning_tolerance_meV: 0.05, target_model: effective, sampler: random,
                  baseline: true, seeds: [0, 1, 2, 3, 4]}
    # On the card's model: its two dots differ, and one U correction for both leaves the
    # effective |t| of such a pair uncertain by more than the 2 % tolerance (docs/design.md,
    # "The many-body certificate": 3 of 6 studies met effective targets, 2026-12-25).
    experimental: {design: experimental, t_target_meV: 0.2, tolerance: 0.02,
                   detuning_tolerance_meV: 0.02, modes: [penalty, constraint],
                   seeds: [0, 1, 2, 3, 4], n_trials: 400}
    # The plaquette on its lattice: |t| within 5 % on all four bonds, detuning <= 0.1 t~,
    # U within 5 %: U/|t| in [170, 208]. U~ = 9.4 meV: the table's U where |t| ~ 0.05 meV.
    # On the card's model: a plaquette's effective |t| is not yet fixed to 5 % (its spin
    # levels need more than a one-band t; docs/design.md), so its certificate reports only.
    plaquette: {design: plaquette, t_target_meV: 0.05, tolerance: 0.05, U_target_meV: 9.4,
                U_tolerance: 0.05, detuning_tolerance_meV: 0.005, modes: [constraint],
                seeds: [0, 1, 2, 3, 4], n_trials: 100}

chains:                       # iterative BO of model chains (paper Fig. 7): results/{name}/
  chain3: {svm_design: model, n_dots: 3, t_target_meV: 0.1, tolerance: 0.05,
           detuning_tolerance_meV: 0.01, n_trials: 300, mode: constraint}
  # At the model's 105 nm the 4-site model's outer dots lose their s-orbital weight (0.9)
  # before the outer bonds reach 0.1 meV (docs/design.md, "Chains"): its gates placed at 90 nm.
  chain4: {svm_design: model, n_dots: 4, pitch_nm: 90.0, t_target_meV: 0.1, tolerance: 0.05,
           detuning_tolerance_meV: 0.01, n_trials: 300, mode: constraint}
  # uniform_barriers and mirror_start default to true (schema)
