$schema: "https://json-schema.org/draft/2020-12/schema"
title: qdlib workflow configuration
description: >
  Every run of the workflow is driven by a config file validated against this schema.
  Keys left out take the defaults given here (the paper's values where the paper gives one).
type: object
additionalProperties: false
default: {}

$defs:
  vector2:
    type: array
    items: {type: number}
    minItems: 2
    maxItems: 2

  lateral_grid:
    type: object
    additionalProperties: false
    description: >
      Lateral (x, y) node grid of the designs and every stage after Poisson, centred on
      centre_nm; Poisson solves on it refined by poisson.lateral_refine.
    properties:
      spacing_nm:
        type: number
        exclusiveMinimum: 0
        default: 5.0
        description: Node spacing h in x and y (nm). Gate edges need not fall on nodes.
      size_nm:
        $ref: "#/$defs/vector2"
        default: [600.0, 400.0]
        description: Box size (Lx, Ly) in nm; each must be a whole multiple of spacing_nm.
      centre_nm:
        $ref: "#/$defs/vector2"
        default: [0.0, 0.0]
        description: Position (x, y) of the box centre in nm.

  model_design:
    type: object
    additionalProperties: false
    required: [kind]
    properties:
      window_gates:
        type: array
        items: {type: string}
        minItems: 5
        maxItems: 5
        description: >
          The two-dot window B_k P_k B_k+1 P_k+1 B_k+2 that the training set samples, the SVM
          classifies and BO tunes, in that order (default: the first five gates).
      fixed_voltages_V:
        type: object
        additionalProperties: {type: number}
        default: {}
        description: Voltages (V) of the gates outside the window, held fixed (missing = 0 V).
      tables:
        $ref: "#/$defs/tables"
      kind: {const: model}
      n_dots:
        type: integer
        minimum: 2
        default: 2
        description: Number of dots N (N plungers, N + 1 barriers); the two-dot window needs 2.
      pitch_nm:
        type: number
        exclusiveMinimum: 0
        default: 105.0
        description: Nominal dot pitch a_nom (nm); plungers at x = (j - (N-1)/2) a_nom.
      plunger_diameter_nm:
        type: number
        exclusiveMinimum: 0
        default: 70.0
        description: Plunger disc diameter d_p (nm).
      barrier_width_nm:
        type: number
        exclusiveMinimum: 0
        default: 15.0
        description: Barrier bar width w along x (nm).
      barrier_length_nm:
        type: number
        exclusiveMinimum: 0
        default: 120.0
        description: Barrier bar length L along y (nm).
      grid:
        $ref: "#/$defs/lateral_grid"
        description: Replaces the top-level grid for this design.

  array_design:
    type: object
    additionalProperties: false
    required: [kind, shape]
    properties:
      window_gates:
        type: array
        items: {type: string}
        minItems: 5
        maxItems: 5
        description: >
          The two-dot window of a row of dots ([1, N]), as a model design's (default: the
          first five gates, the first bond's B P B P B); unused by 2D arrays and columns.
      fixed_voltages_V:
        type: object
        additionalProperties: {type: number}
        default: {}
        description: Voltages (V) of the gates outside the window, held fixed (missing = 0 V).
      kind: {const: array}
      shape:
        type: array
        items: {type: integer, minimum: 1}
        minItems: 2
        maxItems: 2
        description: >
          [rows, cols] of the dot lattice (qdlib.layouts.arrays), at least two dots. A row ([1, N])
          gets the two-dot training set, SVM and studies like a model chain (not its tables
          or chains); a 2D array or a column is solved (design, unit potentials, lattice_table)
          and its studies tune every plunger and bond barrier on the lattice, with no SVM,
          starting from the lattice_table's valid rows (qdlib.tuning.studies.tune_lattice).
      pitch_nm:
        type: number
        exclusiveMinimum: 0
        default: 105.0
        description: Dot pitch a_x along x (nm), between columns.
      pitch_y_nm:
        type: [number, "null"]
        exclusiveMinimum: 0
        default: null
        description: Dot pitch a_y along y (nm), between rows; null takes pitch_nm (square).
      plunger_diameter_nm:
        type: number
        exclusiveMinimum: 0
        default: 70.0
        description: Plunger disc diameter d_p (nm).
      barrier_width_nm:
        type: number
        exclusiveMinimum: 0
        default: 15.0
        description: Width w of every barrier bar across its bond (nm).
      barrier_length_nm:
        type: number
        exclusiveMinimum: 0
        default: 120.0
        description: >
          Length L of every barrier bar along it (nm); in a 2D array L + w below both pitches
          keeps the bars of neighbouring rows and columns apart (sufficient; one gate layer:
          bars cannot cross).
      screen_diameter_nm:
        type: [number, "null"]
        exclusiveMinimum: 0
        default: null
        description: >
          Diameter of a screening disc at the centre of every cell of four dots (nm); null:
          none.
      hubbard:
        type: [object, "null"]
        additionalProperties: false
        default: null
        description: >
          The basis of this array's Hubbard evaluation, over the hubbard block (its table,
          studies and cards): the LCHO basis converged for a two-dot design may not be for an
          array (docs/design.md, "Tuning a plaquette"). null: the hubbard block as it is.
        properties:
          method: {enum: [lcho, grid], description: "lcho (the hubbard block's) or grid."}
          n_shell: {type: integer, minimum: 0, description: Highest LCHO shell n + m.}
      lattice_table:
        type: [object, "null"]
        additionalProperties: false
        required: [voltages_V, barrier_V]
        default: null
        description: >
          Hubbard parameters on the lattice (t on every bond and diagonal, U, e, J, lever
          arms) with the barrier gates swept together: results/{design}/hubbard_lattice.nc
          (qdlib.tables.lattice). null: no table. A study of the array needs it: its valid rows
          closest to the target are the first trials, its voltages those of the fixed gates.
        properties:
          voltages_V:
            type: object
            additionalProperties: {type: number}
            description: Voltage (V) of every gate of the array.
          barrier_gates:
            type: [array, "null"]
            items: {type: string}
            minItems: 1
            default: null
            description: The swept gates; null takes the barrier of every bond.
          barrier_V:
            type: array
            items: {type: number}
            minItems: 1
            description: Their voltages (V), one table row each.
          equalise_tol_meV:
            type: [number, "null"]
            exclusiveMinimum: 0
            default: 0.001
            description: >
              At every row the plungers are corrected (virtual gates, within
              trainset.bounds_V) until the on-site energies agree within this (meV); null keeps
              the given plunger voltages.
      grid:
        $ref: "#/$defs/lateral_grid"
        description: Replaces the top-level grid for this design (a square box for C4).

  shape_gate:
    type: object
    additionalProperties: false
    required: [name, role, shape]
    properties:
      name: {type: string, pattern: "^[A-Za-z][A-Za-z0-9_]*$", description: Gate name.}
      role: {enum: [plunger, barrier, accumulation, screening]}
      shape: {enum: [rectangle, disc, polygon]}
      x_nm: {$ref: "#/$defs/vector2", description: "rectangle: [x0, x1] (nm)"}
      y_nm: {$ref: "#/$defs/vector2", description: "rectangle: [y0, y1] (nm)"}
      centre_nm: {$ref: "#/$defs/vector2", description: "disc: centre (x, y) (nm)"}
      diameter_nm: {type: number, exclusiveMinimum: 0, description: "disc: diameter (nm)"}
      vertices_nm:
        type: array
        minItems: 3
        items: {$ref: "#/$defs/vector2"}
        description: "polygon: vertices [[x, y], ...] (nm)"
    allOf:
      - if: {properties: {shape: {const: rectangle}}}
        then: {required: [x_nm, y_nm]}
      - if: {properties: {shape: {const: disc}}}
        then: {required: [centre_nm, diameter_nm]}
      - if: {properties: {shape: {const: polygon}}}
        then: {required: [vertices_nm]}

  shapes_design:
    type: object
    additionalProperties: false
    required: [kind, gates]
    properties:
      window_gates:
        type: array
        items: {type: string}
        minItems: 5
        maxItems: 5
        description: >
          The two-dot window B_k P_k B_k+1 P_k+1 B_k+2 that the training set samples, the SVM
          classifies and BO tunes, in that order (default: the first five gates).
      fixed_voltages_V:
        type: object
        additionalProperties: {type: number}
        default: {}
        description: Voltages (V) of the gates outside the window, held fixed (missing = 0 V).
      tables:
        $ref: "#/$defs/tables"
      kind: {const: shapes}
      gates:
        type: array
        minItems: 1
        items: {$ref: "#/$defs/shape_gate"}
        description: Gates in canonical order.
      dot_centres_nm:
        type: array
        items: {$ref: "#/$defs/vector2"}
        description: Dot centres (x, y) in nm; default the plunger centroids.
      grid:
        $ref: "#/$defs/lateral_grid"
        description: Replaces the top-level grid for this design.

  image_design:
    type: object
    additionalProperties: false
    required: [kind, image, legend]
    properties:
      window_gates:
        type: array
        items: {type: string}
        minItems: 5
        maxItems: 5
        description: >
          The two-dot window B_k P_k B_k+1 P_k+1 B_k+2 that the training set samples, the SVM
          classifies and BO tunes, in that order (default: the first five gates).
      fixed_voltages_V:
        type: object
        additionalProperties: {type: number}
        default: {}
        description: Voltages (V) of the gates outside the window, held fixed (missing = 0 V).
      tables:
        $ref: "#/$defs/tables"
      kind: {const: image}
      image:
        type: string
        description: >
          Path of the PNG gate image. Relative paths are looked up in the working directory,
          then in the qdlib project folder (where the shipped designs live).
      legend:
        type: string
        description: Path of the YAML legend of the image (same lookup as image).
      grid:
        $ref: "#/$defs/lateral_grid"
        description: Replaces the top-level grid for this design.

  gds_design:
    type: object
    additionalProperties: false
    required: [kind, gds, legend]
    properties:
      window_gates:
        type: array
        items: {type: string}
        minItems: 5
        maxItems: 5
        description: >
          The two-dot window B_k P_k B_k+1 P_k+1 B_k+2 that the training set samples, the SVM
          classifies and BO tunes, in that order (default: the first five gates).
      fixed_voltages_V:
        type: object
        additionalProperties: {type: number}
        default: {}
        description: Voltages (V) of the gates outside the window, held fixed (missing = 0 V).
      tables:
        $ref: "#/$defs/tables"
      kind: {const: gds}
      gds:
        type: string
        description: >
          Path of the GDSII layout (.gds). Relative paths are looked up in the working
          directory, then in the qdlib project folder (where the shipped designs live).
      legend:
        type: string
        description: >
          Path of the YAML legend of the layout (config/gds_legend_schema.yaml: gates by
          layer, cell or label, and where the layout's origin lies; same lookup as gds).
      grid:
        $ref: "#/$defs/lateral_grid"
        description: Replaces the top-level grid for this design.

  tables:
    type: object
    additionalProperties: false
    description: Hubbard tables of a design (paper Fig. 3); leave out to skip them.
    required: [voltages_V, pitches_nm]
    properties:
      voltages_V:
        type: object
        additionalProperties: {type: number}
        description: Voltages (V) of the window gates at which the tables are computed.
      pitches_nm:
        type: array
        items: {type: number, exclusiveMinimum: 0}
        minItems: 2
        description: Dot pitches a (nm) of the t, U, U/t table (pitch by translation).
      barrier_gate:
        type: string
        default: B1
        description: Gate swept in the |t| vs barrier-voltage table.
      barrier_V:
        type: array
        items: {type: number}
        default: []
        description: Its voltages (V); empty skips the table.
      barrier_pitches_nm:
        type: array
        items: {type: number, exclusiveMinimum: 0}
        default: []
        description: Pitches (nm) of the barrier table.
      convergence_barrier_V:
        type: array
        items: {type: number}
        default: []
        description: >
          barrier_gate voltages (V), at the tables' other voltages and the nominal pitch, of
          the t convergence study (results/{design}/t_convergence.nc: Schrodinger grid and
          n_shell at a fixed potential); empty skips it.
      variants:
        type: array
        default: []
        description: >
          Model designs only: geometry variants (plunger diameter r, barrier width w) re-solved
          with Poisson and tabulated against the pitch beside the nominal design.
        items:
          type: object
          additionalProperties: false
          minProperties: 1
          properties:
            plunger_diameter_nm: {type: number, exclusiveMinimum: 0}
            barrier_width_nm: {type: number, exclusiveMinimum: 0}
      validation_pitches_nm:
        type: array
        items: {type: number, exclusiveMinimum: 0}
        default: []
        description: >
          Model designs only: pitches (nm) at which Poisson is re-solved with the gates moved,
          to validate the translation approximation and lcho against grid.

  design:
    type: object
    required: [kind]
    properties:
      kind:
        enum: [model, array, shapes, image, gds]
        description: >
          model (parametric chain), array (parametric rows x columns lattice), shapes
          (listed in nm), image (PNG + legend) or gds (GDSII layout + legend).
    allOf:
      - if: {properties: {kind: {const: model}}}
        then: {$ref: "#/$defs/model_design"}
      - if: {properties: {kind: {const: array}}}
        then: {$ref: "#/$defs/array_design"}
      - if: {properties: {kind: {const: shapes}}}
        then: {$ref: "#/$defs/shapes_design"}
      - if: {properties: {kind: {const: image}}}
        then: {$ref: "#/$defs/image_design"}
      - if: {properties: {kind: {const: gds}}}
        then: {$ref: "#/$defs/gds_design"}

properties:
  run:
    type: object
    additionalProperties: false
    default: {}
    description: What this run is called, where it writes and whether it makes the baselines.
    properties:
      name:
        type: string
        pattern: "^([A-Za-z0-9][A-Za-z0-9_-]*)?$"
        default: ""
        description: >
          Name of the run: its files go to results/{name}/ and logs/{name}/, so that runs of
          different configs never share caches. Empty: the default config writes results/,
          any other config is named after its file (qdlib.config.derived_run_name).
      baselines:
        type: boolean
        default: false
        description: >
          Also make the studies marked `baseline: true` (config/baselines.yaml turns this on
          for `make baselines`). The run's folders stay the same, so the baselines add to the
          run's other results instead of recomputing them.

  seed:
    type: integer
    minimum: 0
    maximum: 4294967295
    default: 0
    description: Base seed of every random step of the workflow (NumPy, Optuna and scikit-learn take 32-bit seeds).

  material:
    type: object
    additionalProperties: false
    default: {}
    properties:
      effective_mass:
        type: number
        exclusiveMinimum: 0
        default: 0.06
        description: Effective mass m*/m_e of the carriers (paper 0.06).
      eps_r:
        type: number
        exclusiveMinimum: 0
        default: 16.0
        description: Relative permittivity for the carrier-carrier interaction (paper 16).
      carrier:
        enum: [electron, hole]
        default: electron
        description: Carrier charge -e (electron) or +e (hole); V = q phi.

  heterostructure:
    type: object
    additionalProperties: false
    default: {}
    properties:
      layers:
        type: array
        minItems: 1
        description: Layers from the top face of the box down (the paper's stack by default).
        default:
          - {name: vacuum, thickness_nm: 30.0, eps_r: 1.0}
          - {name: gates, thickness_nm: 10.0, eps_r: 10.0}
          - {name: spacer, thickness_nm: 30.0, eps_r: 10.0}
          - {name: well, thickness_nm: 130.0, eps_r: 16.0}
        items:
          type: object
          additionalProperties: false
          required: [name, thickness_nm, eps_r]
          properties:
            name: {type: string, description: Layer name (unique).}
            thickness_nm: {type: number, minimum: 0, description: Thickness (nm).}
            eps_r: {type: number, exclusiveMinimum: 0, description: Relative permittivity.}
      gate_layer:
        type: string
        default: gates
        description: Name of the layer the metal gates fill (thickness 0 = a plane of gates).
      two_deg_depth_nm:
        type: number
        exclusiveMinimum: 0
        default: 70.0
        description: Depth of the 2DEG below the top face (nm); must fall on a grid node.
      dz_nm:
        type: number
        exclusiveMinimum: 0
        default: 2.0
        description: Target vertical spacing (nm); each layer gets a whole number of cells.

  grid:
    $ref: "#/$defs/lateral_grid"
    default: {}

  poisson:
    type: object
    additionalProperties: false
    default: {}
    properties:
      rtol:
        type: number
        exclusiveMinimum: 0
        maximum: 1.0e-3
        default: 1.0e-8
        description: Relative residual ||b - A x|| / ||b|| every solve must reach.
      max_iter:
        type: integer
        minimum: 1
        default: 200
        description: Iteration cap of the multigrid-preconditioned CG; reaching it is an error.
      workers:
        type: integer
        minimum: 1
        default: 2
        description: Threads of the batched multigrid solve of all gates (results do not depend on it).
      lateral_refine:
        type: integer
        minimum: 1
        maximum: 4
        default: 2
        description: >
          The Poisson problem is solved on a lateral grid this many times finer than
          grid.spacing_nm (the same box) and the unit potentials are kept at the grid's nodes.
          At 5 nm, t depends by 5-15 % on where gate edges fall in a cell, and 2 (2.5 nm)
          makes it smooth in the gate positions (0.1-0.3 % rms); t is then 2-5 % below its
          Poisson h, dz -> 0 value (docs/design.md, "Convergence of t in the Poisson grid").
      richardson:
        type: boolean
        default: true
        description: >
          Also solve every design at half the lateral and half the vertical Poisson spacing
          and keep the Richardson extrapolation of the three
          (qdlib.electrostatics.richardson.richardson_unit_potentials), on the patch of richardson_margin_nm
          around the dots. Without it t is 2-5 % below its Poisson h, dz -> 0 value on the
          default grid (docs/design.md, "Convergence of t in the Poisson grid").
      richardson_margin_nm:
        type: [number, "null"]
        exclusiveMinimum: 0
        default: 80.0
        description: >
          The h/2 and dz/2 solves cover only the lateral patch reaching this far beyond the
          dot centres, its sides held at the (h, dz) solution (about 2x the plain Poisson
          time and 1.3x its memory on the default grid). null: the whole box (6-7x the time,
          4x the memory: 15 GB for a five-gate design on the default grid).

  labels:
    type: object
    additionalProperties: false
    default: {}
    description: Tight-binding suitability criteria of a sample (paper section II).
    properties:
      n0: {type: integer, minimum: 1, default: 6, description: Number N0 of lowest states (paper 6).}
      p0: {type: number, exclusiveMinimum: 0, maximum: 1, default: 0.05,
           description: Threshold on p = p1 p2 of the density within R of the dots (paper 0.05).}
      radius_nm: {type: number, exclusiveMinimum: 0, default: 50.0,
                  description: Radius R around each dot centre (nm; paper 50).}
      mu_meV: {type: number, default: -150.0,
               description: Chemical potential; the N0-th level must lie at or below it (meV; paper -150).}
      min_barrier_meV: {type: number, minimum: 0, default: 0.0,
                        description: Strict label - smallest saddle above the higher well minimum (meV).}
      label:
        enum: [model, strict, paper]
        default: strict
        description: >
          Label the SVM is trained on (all three are stored in the training set) - model:
          strict and a valid N-site model (hubbard.method, n_shell, margin_nm,
          min_projection_weight, as BO builds it); strict: the paper's criteria and two
          separate wells; paper: the paper's criteria as printed (p and mu only).

  trainset:
    type: object
    additionalProperties: false
    default: {}
    properties:
      n_samples: {type: integer, minimum: 10, default: 50000,
                  description: Uniform voltage samples of the two-dot window (paper 5e4).}
      n_shards: {type: integer, minimum: 1, default: 8,
                 description: Jobs the set is split into; the samples do not depend on it.}
      bounds_V:
        $ref: "#/$defs/vector2"
        default: [-2.0, 2.0]
        description: Voltage box [low, high] of every window gate (V; paper [-2, 2]).
      window_margin_nm: {type: number, exclusiveMinimum: 0, default: 120.0,
                         description: Schrodinger window beyond the outer dot centres (nm).}

  svm:
    type: object
    additionalProperties: false
    default: {}
    properties:
      test_fraction: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1, default: 0.2,
                      description: Held-out stratified share of the training set.}
      C_grid: {type: array, items: {type: number, exclusiveMinimum: 0}, minItems: 1,
               default: [10.0, 100.0, 1000.0, 10000.0], description: SVC C values searched.}
      gamma_grid: {type: array, items: {type: number, exclusiveMinimum: 0}, minItems: 1,
                   default: [0.03, 0.1, 0.3, 1.0],
                   description: RBF gamma values searched (on standardised voltages).}
      class_weight_grid:
        type: array
        minItems: 1
        items: {enum: [null, balanced]}
        default: [null, balanced]
        description: Class weights searched (null = none).
      cv_folds: {type: integer, minimum: 2, default: 3, description: Stratified CV folds.}
      cv_max_samples: {type: integer, minimum: 100, default: 10000,
                       description: CV runs on a stratified subsample of this size, then refits.}
      learning_curve_sizes:
        type: array
        items: {type: integer, minimum: 20}
        default: [1000, 3000, 10000, 40000]
        description: Training-set sizes of the learning curve (capped at the training split).
      n_jobs: {type: integer, minimum: 1, default: 2, description: Parallel CV fits.}
      pitch_check_samples:
        type: integer
        minimum: 0
        default: 300
        description: >
          Accepted and as many rejected training samples relabelled at every solved pitch of
          a design's pitch stack, against the SVM's one verdict (svm_vs_pitch.nc: how the
          filter trained at the nominal pitch does at the others); 0: no check.

  hubbard:
    type: object
    additionalProperties: false
    default: {}
    description: Hubbard parameters (LCHO + Coulomb), used by the tables and by BO.
    properties:
      method:
        enum: [lcho, grid]
        default: lcho
        description: Eigenvectors from the LCHO basis (paper) or the full grid (reference).
      n_shell:
        type: integer
        minimum: 0
        default: 6
        description: >
          Highest oscillator shell n + m of the LCHO basis on every dot (paper: 4; 6 with
          fd_order 4 keeps t within 2 % of its converged value down to 0.05 meV on two-dot
          designs, not on arrays, whose designs set their own basis: docs/design.md).
      fd_order:
        enum: [2, 4]
        default: 4
        description: >
          Finite-difference order of the Laplacian in the Hubbard evaluation (2: the
          5-point stencil, paper; 4: the 9-point cross, O(h^4)). The labels' grid solves
          keep the 5-point stencil.
      coulomb:
        enum: [vegas, fourier]
        default: vegas
        description: U by vegas Monte Carlo (paper) or deterministic polar Fourier quadrature.
      neval:
        type: integer
        minimum: 100
        default: 2000
        description: vegas evaluations per iteration.
      well_width_nm:
        type: number
        minimum: 0
        default: 10.0
        description: >
          Width of the z confinement of the carrier (sin profile) in U; an assumption: the
          2DEG's vertical extent, not the 130 nm substrate.
      margin_nm:
        type: number
        exclusiveMinimum: 0
        default: 120.0
        description: Schrodinger window reaches this far beyond the outer dot centres (nm).
      min_projection_weight:
        type: number
        minimum: 0
        maximum: 1
        default: 0.9
        description: >
          Least weight of every dot's s-orbital in the span of the N lowest states for the
          N-site model to hold; below it a point is invalid (tables NaN, studies the
          penalty). 0 turns the check off.

  manybody:
    type: [object, "null"]
    additionalProperties: false
    default: {}
    description: >
      The many-body certificate on every card of up to 4 dots (qdlib.hubbard.certificate):
      full CI of N carriers in the lowest grid orbitals, beside the card's, the extended and
      the effective one-band models. null: no certificate.
    properties:
      n_orbitals:
        type: integer
        minimum: 4
        default: 20
        description: >
          Grid orbitals M of the CI (the converged default: docs/design.md, "Many-body
          certificate").
      max_determinants:
        type: integer
        minimum: 1
        default: 15000
        description: >
          Largest determinant space of a CI; where n_orbitals would give more (four carriers:
          C(M, 2)^2), the largest M that fits is taken and the certificate says which.
      n_levels:
        type: integer
        minimum: 8
        default: 8
        description: Device levels reported (raised where the spin multiplets need more).
      min_one_band_weight:
        type: number
        exclusiveMinimum: 0
        exclusiveMaximum: 1
        default: 0.5
        description: >
          Least weight of a level in the determinants of the N lowest orbitals for a one-band
          model to hold it; a level below it is an orbital excitation.
      max_residual_meV:
        type: number
        exclusiveMinimum: 0
        default: 0.01
        description: >
          Largest rms miss (meV) of the effective model's fit to the device's one-band levels;
          beyond it the certificate says no one-band model holds.
      max_spin_miss:
        type: number
        exclusiveMinimum: 0
        default: 0.1
        description: >
          Largest rms miss of the effective model's spin levels relative to the device's spin
          band (at least 1e-4 meV wide); beyond it no one-band model holds.
      convergence_orbitals:
        type: array
        items: {type: integer, minimum: 4}
        minItems: 1
        default: [10, 14, 20, 26, 32]
        description: >
          M of the convergence table (results/{design}/manybody_convergence.nc, designs with
          tables.convergence_barrier_V).
      convergence_refinements:
        type: array
        items: {type: integer, minimum: 1}
        minItems: 1
        default: [1, 2]
        description: Grid spacings h / r of the convergence table (the potential interpolated).

  bo:
    type: object
    additionalProperties: false
    default: {}
    description: Bayesian optimisation of the window voltages and the pitch (paper section IV).
    properties:
      n_trials: {type: integer, minimum: 1, default: 200,
                 description: Trials per study at most (a study stops once on target).}
      tolerance: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1, default: 0.01,
                  description: "Target reached when |t/t~ - 1| <= tolerance (below 1: 1 admits t = 0)."}
      pitch_bounds_nm:
        $ref: "#/$defs/vector2"
        default: [90.0, 130.0]
        description: >
          Bounds of the dot pitch a (nm); equal bounds fix the pitch, which is then no
          parameter of the studies and chains.
      pitch_method:
        enum: [replaced, translation]
        default: replaced
        description: >
          How a pitch is realised. replaced: a model design's gates are re-placed at the
          pitch, Poisson solved at knots pitch_spacing_nm apart spanning pitch_bounds_nm
          (and at the nominal pitch) and splined in a per grid node (qdlib.electrostatics.pitch); its tables
          and studies use them, and a design whose gates qdlib cannot re-place (image, shapes, gds, array)
          keeps its drawn pitch in its studies. translation: the paper's approximation, the
          nominal potential's dot strips moved apart (qdlib.electrostatics.translation). A chain's bonds
          would each need their own pitch: under replaced a chain keeps its drawn pitch
          (neither translation nor each gate's potential moved with it reproduces re-placed
          solves, docs/design.md), under translation it takes one a bond.
      pitch_spacing_nm:
        type: number
        exclusiveMinimum: 0
        default: 10.0
        description: >
          Spacing of the solved pitches of bo.pitch_method replaced (nm): at 10 nm the
          spline is within 1 % of direct solves in t (docs/design.md, "Pitch by re-placed
          gates").
      n_startup_trials: {type: integer, minimum: 1, default: 10,
                         description: Start-up trials before the GP takes over.}
      penalty_slope:
        type: number
        minimum: 0
        default: 0.5
        description: >
          Rejected X score log10(2) (1 + s ln(1 + max(-decision, 0))): above every physical
          loss, rising away from the SVM boundary so the GP sees where feasibility lies.
          0 is the paper's constant penalty.
      warm_start_trials:
        type: integer
        minimum: 0
        default: 10
        description: >
          Start-up trials taken from the training set's accepted samples (at the nominal
          pitch) instead of uniform draws; 0 is the paper's uniform start. In a box with ~1 %
          accepted volume uniform draws mostly score the flat penalty.
      warm_start_fraction:
        type: number
        exclusiveMinimum: 0
        maximum: 1
        default: 0.1
        description: >
          Warm-start samples are drawn from this fraction of the accepted ones with the lowest
          tunnel barrier (saddle above the deeper well); 1 draws from all of them. Most
          accepted samples are isolated dots with |t| < 1e-10 meV, on the loss's flat plateau.
      loss:
        enum: [hubbard, paper]
        default: hubbard
        description: >
          hubbard: the t term plus, with a U target, the U term, capped below the penalty;
          paper: the paper's single-t loss (Eq. 5), uncapped.
      equalise_tol_meV:
        type: [number, "null"]
        exclusiveMinimum: 0
        default: 0.001
        description: >
          Inside every trial, the plungers are corrected (virtual gates from the layout) until
          the on-site energies agree within this (meV); null: no correction (the paper).
      refine:
        type: [object, "null"]
        additionalProperties: false
        default: {}
        description: >
          Newton refinement with the virtual gates (qdlib.tuning.refine): from the best valid
          trial with every target within a factor 1 + basin, Newton trials on the Jacobian of ln t and
          ln U in the search parameters; null: the sampler alone (the paper).
        properties:
          basin: {type: number, exclusiveMinimum: 0, default: 1.0,
                  description: "A base trial has every target within a factor 1 + basin."}
          max_tries: {type: integer, minimum: 1, default: 3,
                      description: Newton trials from one base (damped 2^-k) before the sampler goes on.}
          trust: {type: number, exclusiveMinimum: 0, maximum: 1, default: 0.1,
                  description: Largest step per parameter, as a fraction of its range.}
          step: {type: number, exclusiveMinimum: 0, maximum: 0.1, default: 0.005,
                 description: Forward-difference step, as a fraction of each parameter's range.}
          margin: {type: number, minimum: 0, maximum: 1, default: 0.5,
                   description: "A step keeps the SVM decision, to first order, at least this fraction of the base's."}
      storage:
        type: [string, "null"]
        default: null
        description: >
          Optuna storage for every study, shared by several workers: a server URL
          (postgresql+psycopg://user@host:port/db; trials beat every heartbeat_s) or
          journal:PATH (Optuna's journal file); null keeps one SQLite file per study at
          results/{design}/bo/{study}-{mode}-s{seed}.db.
      heartbeat_s:
        type: integer
        minimum: 1
        default: 60
        description: >
          Heartbeat of every RUNNING trial in a server storage (s); a trial silent for three
          intervals is taken for a killed worker's and marked FAIL by the next worker.
      studies:
        type: object
        default: {}
        description: Studies by name; each runs once per mode and seed.
        propertyNames: {pattern: "^[A-Za-z][A-Za-z0-9]*$"}
        additionalProperties:
          type: object
          additionalProperties: false
          required: [design, t_target_meV]
          properties:
            design:
              type: string
              description: >
                Name of the design (its SVM gates the study; a 2D array is tuned on its
                lattice, t~ on every bond, from its lattice_table, with no SVM).
            t_target_meV: {type: number, exclusiveMinimum: 0, description: "Target |t| (meV)."}
            tolerance:
              type: [number, "null"]
              exclusiveMinimum: 0
              exclusiveMaximum: 1
              default: null
              description: "Largest |t/t~ - 1| on target; null takes bo.tolerance."
            U_target_meV:
              type: [number, "null"]
              exclusiveMinimum: 0
              default: null
              description: >
                Optional U target (meV): a loss term, and with U_tolerance a target; without
                U_tolerance it only ranks the trials on target (the study runs all trials).
            U_tolerance:
              type: [number, "null"]
              exclusiveMinimum: 0
              exclusiveMaximum: 1
              default: null
              description: "Largest |U/U~ - 1| on target (needs U_target_meV)."
            target_model:
              enum: [card, effective]
              default: card
              description: >
                What the t and U targets are on: card, the single-particle model (the
                paper's), or effective, the one-band model fitted to the device's many-body
                levels (trials near the targets are certified; needs the manybody block).
            detuning_tolerance_meV:
              type: [number, "null"]
              exclusiveMinimum: 0
              default: null
              description: >
                Largest max_ij |e_i - e_j| (meV) of a trial on target; null: no detuning
                target.
            modes:
              type: array
              items: {enum: [penalty, constraint]}
              minItems: 1
              uniqueItems: true
              default: [penalty]
              description: penalty (the paper's loss) and/or constraint (SVM as Optuna constraint).
            seeds:
              type: array
              items: {type: integer, minimum: 0, maximum: 4294967295}
              minItems: 1
              uniqueItems: true
              default: [0]
              description: One study per seed.
            sampler: {enum: [gp, tpe, random], default: gp}
            baseline:
              type: boolean
              default: false
              description: >
                A baseline to compare with (samplers.png, the BO table), not a result: made only
                when run.baselines is on (`make baselines`), so that the default run stays short.
            n_trials:
              type: [integer, "null"]
              minimum: 1
              default: null
              description: Trials of this study at most; null takes bo.n_trials.

  chains:
    type: object
    default: {}
    description: Iterative BO of N-dot model chains (paper Fig. 7); the name is results/{name}/.
    propertyNames: {pattern: "^[A-Za-z][A-Za-z0-9]*$"}
    additionalProperties:
      type: object
      additionalProperties: false
      required: [svm_design, n_dots, t_target_meV]
      properties:
        svm_design:
          type: string
          description: Model design whose two-dot SVM classifies every window; its geometry is reused.
        n_dots: {type: integer, minimum: 2, description: Number of dots N.}
        pitch_nm:
          type: [number, "null"]
          exclusiveMinimum: 0
          default: null
          description: >
            The chain's gates placed at this pitch (nm) and solved there (its own Poisson
            solve, every bond the same pitch); null: the svm_design's pitch_nm.
        t_target_meV: {type: number, exclusiveMinimum: 0, description: "Target |t| of every bond (meV)."}
        tolerance: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1, default: 0.1,
                    description: "Every bond within |t/t~ - 1| <= tolerance (paper 10 %; below 1)."}
        detuning_tolerance_meV:
          type: [number, "null"]
          exclusiveMinimum: 0
          default: null
          description: >
            Largest max_ij |e_i - e_j| (meV) over the dots modelled in a step for a trial on
            target; null: no detuning target.
        n_trials: {type: integer, minimum: 1, default: 300, description: Trials per step at most.}
        mode: {enum: [penalty, constraint], default: penalty}
        seed: {type: integer, minimum: 0, maximum: 4294967295, default: 0}
        uniform_barriers:
          type: boolean
          default: true
          description: >
            Every step but the last sets its new outer barrier equal to its inner one instead
            of tuning it (it becomes the next bond's barrier); false is the paper's procedure.
        mirror_start:
          type: boolean
          default: true
          description: >
            In every step the gates and pitches not tuned yet follow the trial as its mirror
            image about the new plunger, and the Hubbard model holds every dot that defines;
            false keeps them at the centre of their range and models the first k + 2 dots.
        polish_trials:
          type: integer
          minimum: 0
          default: 40
          description: >
            When the last step's pick misses a target with every bond within a factor 10:
            trials of a last study that frees every barrier and the last step's gates and pitch
            and puts every bond on target with Newton trials on the virtual gates (needs
            bo.refine); 0: no polish, the paper's procedure.

  designs:
    type: object
    default: {}
    description: Gate designs to process, by name (the name is the results/ folder).
    propertyNames: {pattern: "^[A-Za-z][A-Za-z0-9_-]*$"}
    additionalProperties: {$ref: "#/$defs/design"}
