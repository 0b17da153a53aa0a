rule bo_study:
    """One Optuna GP study of the window voltages and pitch for a target t (SVM-gated).

    The study's database, results/{design}/bo/{study}-{mode}-s{seed}.db, is deliberately not
    an output: Snakemake deletes outputs before a job runs, and the database is what lets an
    interrupted study resume. One made with other settings or on other inputs (file digests,
    hubbard, material, qdlib version) is renamed .db.stale-<UTC time> and the study started
    afresh, with a warning in the log.
    """
    input:
        unpack(stack_input),
        unit=result("{design}/unit_potentials.nc"),
        design=result("{design}/design.nc"),
        svm_model=result("{design}/svm.joblib"),
        trainset=result("{design}/trainset.nc"),
    output:
        dataset=result("{design}/bo/{study}-{mode}-s{seed}.nc"),
        summary=result("{design}/bo/{study}-{mode}-s{seed}.json"),
    log:
        logfile("{design}/bo/{study}-{mode}-s{seed}.log"),
    benchmark:
        benchfile("{design}/bo/{study}-{mode}-s{seed}.tsv")
    wildcard_constraints:
        design=one_of(WINDOW_DESIGNS),
    conda:
        "../envs/qdlib.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=120,
    params:
        study=study_config,
        bo=BO_SETTINGS,
        bounds=config["trainset"]["bounds_V"],
        label=SVM_LABEL,
        hubbard=config["hubbard"],
        manybody=config["manybody"],
        material=config["material"],
        database=lambda wc: f"{study_stem(RESULTS, wc.design, wc.study, wc.mode, wc.seed)}.db",
        version=QDLIB_VERSION,
    script:
        "../scripts/bo_study.py"


rule lattice_study:
    """One study of a 2D array on its lattice: every plunger and bond barrier, t on every bond.

    No SVM: the N-site model's own validity check judges each trial, and the first trials are
    the valid rows of the design's lattice table (qdlib.tuning.studies.tune_lattice). Its
    database resumes and is set aside like a two-dot study's.
    """
    input:
        unit=result("{design}/unit_potentials.nc"),
        design=result("{design}/design.nc"),
        table=result("{design}/hubbard_lattice.nc"),
    output:
        dataset=result("{design}/bo/{study}-{mode}-s{seed}.nc"),
        summary=result("{design}/bo/{study}-{mode}-s{seed}.json"),
    log:
        logfile("{design}/bo/{study}-{mode}-s{seed}.log"),
    benchmark:
        benchfile("{design}/bo/{study}-{mode}-s{seed}.tsv")
    wildcard_constraints:
        design=one_of(LATTICE_DESIGNS),
    conda:
        "../envs/qdlib.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=120,
    params:
        study=study_config,
        bo=BO_SETTINGS,
        bounds=config["trainset"]["bounds_V"],
        hubbard=lambda wc: design_hubbard(config, wc.design),
        manybody=config["manybody"],
        material=config["material"],
        database=lambda wc: f"{study_stem(RESULTS, wc.design, wc.study, wc.mode, wc.seed)}.db",
        version=QDLIB_VERSION,
    script:
        "../scripts/bo_study.py"


rule chain:
    """Iterative BO of an N-dot chain (paper Fig. 7), the two-dot SVM on every window.

    Its database, results/{chain}/bo/chain.db, resumes like a study's and is set aside the
    same way (the steps checked before the differing one are copied into the fresh file).
    """
    input:
        unit=result("{chain}/unit_potentials.nc"),
        design=result("{chain}/design.nc"),
        svm_model=lambda wc: f"{RESULTS}{chain_svm_design(wc)}/svm.joblib",
        trainset=lambda wc: f"{RESULTS}{chain_svm_design(wc)}/trainset.nc",
    output:
        dataset=result("{chain}/chain_bo.nc"),
        summary=result("{chain}/chain_bo.json"),
    log:
        logfile("{chain}/chain_bo.log"),
    benchmark:
        benchfile("{chain}/chain_bo.tsv")
    wildcard_constraints:
        chain=one_of(config["chains"]),
    # The longest jobs after the SVM (the 4-dot chain: about 20 min): started before the
    # studies that become ready with them, so that none runs alone at the end of the run.
    priority: 5
    conda:
        "../envs/qdlib.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=240,
    params:
        chain=lambda wc: config["chains"][wc.chain],
        bo=BO_SETTINGS,
        bounds=config["trainset"]["bounds_V"],
        label=SVM_LABEL,
        hubbard=config["hubbard"],
        manybody=config["manybody"],
        material=config["material"],
        database=lambda wc: f"{RESULTS}{wc.chain}/bo/chain.db",
        version=QDLIB_VERSION,
    script:
        "../scripts/chain_bo.py"


rule bo_table:
    """Every configured study's seeds pooled (qdlib.tuning.results.studies_table), the BO rows of the results page."""
    input:
        lambda wc: [path for path in study_targets() if path.endswith(".json")],
    output:
        result("bo_summary.json"),
    log:
        logfile("bo_summary.log"),
    conda:
        "../envs/qdlib.yaml"
    threads: 1
    resources:
        mem_mb=500,
        runtime=5,
    params:
        version=QDLIB_VERSION,
    script:
        "../scripts/bo_table.py"
