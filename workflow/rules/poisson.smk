rule unit_potentials:
    """One unit-voltage potential per gate at the 2DEG (3D Poisson, line-multigrid batched CG)."""
    input:
        unpack(design_files),
        design=result("{design}/design.nc"),
    output:
        result("{design}/unit_potentials.nc"),
    log:
        logfile("{design}/unit_potentials.log"),
    benchmark:
        benchfile("{design}/unit_potentials.tsv")
    # Ahead of any ready study: a one-thread study started first would hold a core while a
    # two-thread solve, and every study behind it, waits.
    priority: 10
    conda:
        "../envs/qdlib.yaml"
    threads: lambda wc: config["poisson"]["workers"]
    resources:
        mem_mb=lambda wc: poisson_job_request_mb(wc.design),
        runtime=60,
    params:
        poisson=config["poisson"],
        spec=lambda wc: geometry_spec(DESIGN_SPECS[wc.design]),
        grid=config["grid"],
        version=QDLIB_VERSION,
    script:
        "../scripts/unit_potentials.py"


rule pitch_stack:
    """A model design's unit potentials solved with its gates re-placed at each knot of the
    pitch box, stacked for the spline in the pitch (qdlib.electrostatics.pitch)."""
    input:
        unpack(stack_solves),
    output:
        result("{design}/unit_potentials_vs_pitch.nc"),
    log:
        logfile("{design}/pitch_stack.log"),
    benchmark:
        benchfile("{design}/pitch_stack.tsv")
    conda:
        "../envs/qdlib.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    params:
        pitches=lambda wc: list(pitch_knots(wc.design)),
        nominal=lambda wc: DESIGN_SPECS[wc.design]["pitch_nm"],
        version=QDLIB_VERSION,
    script:
        "../scripts/pitch_stack.py"
