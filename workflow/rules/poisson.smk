rule unit_potentials:
    """One unit-voltage potential per gate at the 2DEG (3D Poisson, line-multigrid batched CG)."""
    input:
        result("{design}/design.nc"),
    output:
        result("{design}/unit_potentials.nc"),
    log:
        logfile("{design}/unit_potentials.log"),
    benchmark:
        benchfile("{design}/unit_potentials.tsv")
    conda:
        "../envs/qdlib.yaml"
    threads: lambda wc: config["poisson"]["workers"]
    resources:
        # Measured peak 4.8 GB at lateral_refine 2 on the default grid; unknowns grow as its
        # square.
        mem_mb=3000 * config["poisson"]["lateral_refine"] ** 2,
        runtime=60,
    params:
        poisson=config["poisson"],
        version=QDLIB_VERSION,
    script:
        "../scripts/unit_potentials.py"
