rule bo_study:
    """One Optuna GP study of the window voltages and pitch for a target t (SVM-gated).

    The study's database, results/{design}/bo/{study}-{mode}-s{seed}.db, is deliberately not
    an output: Snakemake deletes outputs before a job runs, and the database is what lets an
    interrupted study resume.
    """
    input:
        unit="results/{design}/unit_potentials.nc",
        design="results/{design}/design.nc",
        svm="results/{design}/svm.joblib",
        trainset="results/{design}/trainset.nc",
    output:
        dataset="results/{design}/bo/{study}-{mode}-s{seed}.nc",
        summary="results/{design}/bo/{study}-{mode}-s{seed}.json",
    log:
        "logs/{design}/bo/{study}-{mode}-s{seed}.log",
    benchmark:
        "benchmarks/out/{design}/bo/{study}-{mode}-s{seed}.tsv"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=120,
    params:
        # The slices tune_study reads: this study, bo, its design, trainset box, hubbard, material.
        config=lambda wc: {
            "bo": config["bo"] | {"studies": {wc.study: study_config(wc)}},
            "designs": {wc.design: config["designs"][wc.design]},
            "trainset": {"bounds_V": config["trainset"]["bounds_V"]},
            "labels": {"strict": config["labels"]["strict"]},
            "hubbard": config["hubbard"],
            "material": config["material"],
        },
        database=lambda wc: f"results/{wc.design}/bo/{wc.study}-{wc.mode}-s{wc.seed}.db",
        version=QDLIB_VERSION,
    script:
        "../scripts/bo_study.py"


rule chain:
    """Iterative BO of an N-dot chain (paper Fig. 7), the two-dot SVM on every window."""
    input:
        unit="results/{chain}/unit_potentials.nc",
        design="results/{chain}/design.nc",
        svm=lambda wc: f"results/{config['chains'][wc.chain]['svm_design']}/svm.joblib",
        trainset=lambda wc: f"results/{config['chains'][wc.chain]['svm_design']}/trainset.nc",
    output:
        dataset="results/{chain}/chain_bo.nc",
        summary="results/{chain}/chain_bo.json",
    log:
        "logs/{chain}/chain_bo.log",
    benchmark:
        "benchmarks/out/{chain}/chain_bo.tsv"
    wildcard_constraints:
        chain="|".join(config["chains"]) if config["chains"] else "(?!)",
    threads: 1
    resources:
        mem_mb=2000,
        runtime=240,
    params:
        chain=lambda wc: config["chains"][wc.chain],
        bo=config["bo"],
        hubbard=config["hubbard"],
        bounds=config["trainset"]["bounds_V"],
        material=config["material"],
        label="strict" if config["labels"]["strict"] else "paper",
        database=lambda wc: f"results/{wc.chain}/bo/chain.db",
        version=QDLIB_VERSION,
    script:
        "../scripts/chain_bo.py"


rule bo_table:
    """Every configured study's seeds pooled (qdlib.bo.studies_table): the README's BO rows."""
    input:
        lambda wc: [path for path in study_targets() if path.endswith(".json")],
    output:
        "results/bo_summary.json",
    log:
        "logs/bo_summary.log",
    threads: 1
    resources:
        mem_mb=500,
        runtime=5,
    params:
        version=QDLIB_VERSION,
    script:
        "../scripts/bo_table.py"
