rule trainset_shard:
    """Label one shard of the uniform voltage samples (Schrodinger solve + TB criteria)."""
    input:
        unit=result("{design}/unit_potentials.nc"),
        design=result("{design}/design.nc"),
    output:
        result("{design}/trainset/shard_{shard}.nc"),
    log:
        logfile("{design}/trainset_shard_{shard}.log"),
    benchmark:
        benchfile("{design}/trainset_shard_{shard}.tsv")
    conda:
        "../envs/qdlib.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=60,
    params:
        trainset=config["trainset"],
        labels=LABEL_CRITERIA,
        hubbard=MODEL_CHECK,
        material=config["material"],
        seed=config["seed"],
        version=QDLIB_VERSION,
    script:
        "../scripts/trainset_shard.py"


rule trainset:
    """Gather the shards into one training set."""
    input:
        expand(
            result("{{design}}/trainset/shard_{shard}.nc"),
            shard=range(config["trainset"]["n_shards"]),
        ),
    output:
        result("{design}/trainset.nc"),
    log:
        logfile("{design}/trainset.log"),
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
