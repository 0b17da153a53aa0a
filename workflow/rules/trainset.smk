rule trainset_shard:
    """Label one shard of the uniform voltage samples (Schrodinger solve + TB criteria)."""
    input:
        unit="results/{design}/unit_potentials.nc",
        design="results/{design}/design.nc",
    output:
        "results/{design}/trainset/shard_{shard}.nc",
    log:
        "logs/{design}/trainset_shard_{shard}.log",
    benchmark:
        "benchmarks/out/{design}/trainset_shard_{shard}.tsv"
    conda:
        "../envs/qdlib.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=60,
    params:
        trainset=config["trainset"],
        labels=config["labels"],
        material=config["material"],
        seed=config["seed"],
        version=QDLIB_VERSION,
    script:
        "../scripts/trainset_shard.py"


rule trainset:
    """Gather the shards into one training set."""
    input:
        expand(
            "results/{{design}}/trainset/shard_{shard}.nc",
            shard=range(config["trainset"]["n_shards"]),
        ),
    output:
        "results/{design}/trainset.nc",
    log:
        "logs/{design}/trainset.log",
    conda:
        "../envs/qdlib.yaml"
    threads: 1
    resources:
        mem_mb=4000,
        runtime=10,
    params:
        version=QDLIB_VERSION,
    script:
        "../scripts/trainset.py"
