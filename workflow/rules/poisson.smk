rule unit_potentials:
    """One unit-voltage potential per gate at the 2DEG (3D Poisson, line-multigrid batched CG)."""
    input:
        "results/{design}/design.nc",
    output:
        "results/{design}/unit_potentials.nc",
    log:
        "logs/{design}/unit_potentials.log",
    benchmark:
        "benchmarks/out/{design}/unit_potentials.tsv"
    conda:
        "../envs/qdlib.yaml"
    threads: lambda wc: config["poisson"]["workers"]
    resources:
        mem_mb=12000,
        runtime=60,
    params:
        poisson=config["poisson"],
        version=QDLIB_VERSION,
    script:
        "../scripts/unit_potentials.py"
