rule hubbard_vs_pitch:
    """t, U (bare and screened), U/t, e and J against the dot pitch (paper Fig. 3a, b),
    nominal + variants."""
    input:
        unpack(stack_input),
        nominal=result("{design}/unit_potentials.nc"),
        design=result("{design}/design.nc"),
        variants=variant_units,
        variant_designs=variant_records,
    output:
        result("{design}/hubbard_vs_pitch.nc"),
    log:
        logfile("{design}/hubbard_vs_pitch.log"),
    benchmark:
        benchfile("{design}/hubbard_vs_pitch.tsv")
    conda:
        "../envs/qdlib.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=30,
    params:
        tables=lambda wc: tables(wc.design),
        hubbard=config["hubbard"],
        material=config["material"],
        seed=config["seed"],
        version=QDLIB_VERSION,
    script:
        "../scripts/hubbard_vs_pitch.py"


rule hubbard_vs_barrier:
    """|t| against one barrier voltage for several pitches (paper Fig. 3c, d)."""
    input:
        unpack(stack_input),
        unit=result("{design}/unit_potentials.nc"),
        design=result("{design}/design.nc"),
    output:
        result("{design}/hubbard_vs_barrier.nc"),
    log:
        logfile("{design}/hubbard_vs_barrier.log"),
    benchmark:
        benchfile("{design}/hubbard_vs_barrier.tsv")
    conda:
        "../envs/qdlib.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=30,
    params:
        tables=lambda wc: tables(wc.design),
        hubbard=config["hubbard"],
        material=config["material"],
        version=QDLIB_VERSION,
    script:
        "../scripts/hubbard_vs_barrier.py"


rule hubbard_validation:
    """Pitch by translation and by the stack's spline vs gates re-placed at the pitch; lcho
    vs grid (model designs)."""
    input:
        unpack(stack_input),
        design=result("{design}/design.nc"),
        nominal=result("{design}/unit_potentials.nc"),
        exact=validation_units,
    output:
        result("{design}/hubbard_validation.nc"),
    log:
        logfile("{design}/hubbard_validation.log"),
    benchmark:
        benchfile("{design}/hubbard_validation.tsv")
    conda:
        "../envs/qdlib.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=30,
    params:
        tables=lambda wc: tables(wc.design),
        hubbard=config["hubbard"],
        material=config["material"],
        version=QDLIB_VERSION,
    script:
        "../scripts/hubbard_validation.py"


rule t_convergence:
    """t against the Schrodinger grid spacing and n_shell at a fixed potential (issue 12)."""
    input:
        unit=result("{design}/unit_potentials.nc"),
        design=result("{design}/design.nc"),
    output:
        result("{design}/t_convergence.nc"),
    log:
        logfile("{design}/t_convergence.log"),
    benchmark:
        benchfile("{design}/t_convergence.tsv")
    conda:
        "../envs/qdlib.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=30,
    params:
        tables=lambda wc: tables(wc.design),
        hubbard=config["hubbard"],
        material=config["material"],
    script:
        "../scripts/t_convergence.py"


rule poisson_convergence:
    """t against the Poisson grid's lateral and vertical spacing (issue 12; `make baselines`)."""
    input:
        unpack(design_files),
        design=result("{design}/design.nc"),
    output:
        result("{design}/poisson_convergence.nc"),
    log:
        logfile("{design}/poisson_convergence.log"),
    benchmark:
        benchfile("{design}/poisson_convergence.tsv")
    conda:
        "../envs/qdlib.yaml"
    threads: lambda wc: config["poisson"]["workers"]
    resources:
        mem_mb=lambda wc: poisson_job_request_mb(wc.design, whole_box=True),
        runtime=60,
    params:
        spec=lambda wc: geometry_spec(DESIGN_SPECS[wc.design]),
        grid=config["grid"],
        poisson=config["poisson"],
        heterostructure=config["heterostructure"],
        tables=lambda wc: tables(wc.design),
        hubbard=config["hubbard"],
        material=config["material"],
        version=QDLIB_VERSION,
    script:
        "../scripts/poisson_convergence.py"


rule hubbard_lattice:
    """Hubbard parameters of an array on its lattice, the bond barriers swept together."""
    input:
        unit=result("{design}/unit_potentials.nc"),
        design=result("{design}/design.nc"),
    output:
        result("{design}/hubbard_lattice.nc"),
    log:
        logfile("{design}/hubbard_lattice.log"),
    benchmark:
        benchfile("{design}/hubbard_lattice.tsv")
    conda:
        "../envs/qdlib.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=30,
    params:
        spec=lambda wc: {
            key: config["designs"][wc.design][key]
            for key in ("shape", "lattice_table")
        },
        hubbard=lambda wc: design_hubbard(config, wc.design),
        material=config["material"],
        seed=config["seed"],
        bounds=config["trainset"]["bounds_V"],
        version=QDLIB_VERSION,
    script:
        "../scripts/hubbard_lattice.py"


rule manybody_vs_barrier:
    """The card's and the effective model (many-body certificate) over the barrier sweep:
    the table the effective U targets are chosen from."""
    input:
        unpack(stack_input),
        unit=result("{design}/unit_potentials.nc"),
        design=result("{design}/design.nc"),
    output:
        result("{design}/manybody_vs_barrier.nc"),
    log:
        logfile("{design}/manybody_vs_barrier.log"),
    benchmark:
        benchfile("{design}/manybody_vs_barrier.tsv")
    conda:
        "../envs/qdlib.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=60,
    params:
        tables=lambda wc: tables(wc.design),
        hubbard=config["hubbard"],
        manybody=config["manybody"],
        material=config["material"],
        version=QDLIB_VERSION,
    script:
        "../scripts/manybody_vs_barrier.py"


rule manybody_convergence:
    """The many-body certificate against the CI's orbitals M and the grid spacing h, at the
    tables' voltages and the nominal pitch."""
    input:
        unit=result("{design}/unit_potentials.nc"),
        design=result("{design}/design.nc"),
    output:
        result("{design}/manybody_convergence.nc"),
    log:
        logfile("{design}/manybody_convergence.log"),
    benchmark:
        benchfile("{design}/manybody_convergence.tsv")
    conda:
        "../envs/qdlib.yaml"
    threads: 1
    resources:
        mem_mb=4000,
        runtime=60,
    params:
        tables=lambda wc: tables(wc.design),
        hubbard=config["hubbard"],
        manybody=config["manybody"],
        material=config["material"],
        version=QDLIB_VERSION,
    script:
        "../scripts/manybody_convergence.py"
