rule svm:
    """RBF SVM filter of the window voltages, chosen by stratified CV, scored on held-out data."""
    input:
        result("{design}/trainset.nc"),
    output:
        model=result("{design}/svm.joblib"),
        metrics=result("{design}/svm_metrics.json"),
    log:
        logfile("{design}/svm.log"),
    benchmark:
        benchfile("{design}/svm.tsv")
    conda:
        "../envs/qdlib.yaml"
    threads: config["svm"]["n_jobs"]
    resources:
        mem_mb=4000,
        runtime=60,
    params:
        svm=SVM_FIT,
        label=SVM_LABEL,
        seed=config["seed"],
        version=QDLIB_VERSION,
    script:
        "../scripts/svm.py"


rule learning_curve:
    """SVM scores and the accepted fraction of predictions vs training-set size (Fig. 2f)."""
    input:
        result("{design}/trainset.nc"),
    output:
        result("{design}/learning_curve.nc"),
    log:
        logfile("{design}/learning_curve.log"),
    benchmark:
        benchfile("{design}/learning_curve.tsv")
    conda:
        "../envs/qdlib.yaml"
    threads: config["svm"]["n_jobs"]
    resources:
        mem_mb=4000,
        runtime=60,
    params:
        svm=SVM_FIT,
        label=SVM_LABEL,
        seed=config["seed"],
        version=QDLIB_VERSION,
    script:
        "../scripts/learning_curve.py"


rule svm_vs_pitch:
    """The SVM (trained at the nominal pitch) against labels with the gates re-placed at each
    solved pitch (qdlib.tables.svm_pitch)."""
    input:
        stack=result("{design}/unit_potentials_vs_pitch.nc"),
        design=result("{design}/design.nc"),
        trainset=result("{design}/trainset.nc"),
        svm_model=result("{design}/svm.joblib"),
    output:
        result("{design}/svm_vs_pitch.nc"),
    log:
        logfile("{design}/svm_vs_pitch.log"),
    benchmark:
        benchfile("{design}/svm_vs_pitch.tsv")
    conda:
        "../envs/qdlib.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=30,
    params:
        n=config["svm"]["pitch_check_samples"],
        trainset=config["trainset"],
        labels=LABEL_CRITERIA,
        label=SVM_LABEL,
        hubbard=MODEL_CHECK,
        material=config["material"],
        seed=config["seed"],
        version=QDLIB_VERSION,
    script:
        "../scripts/svm_vs_pitch.py"
