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
        svm=config["svm"],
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
        svm=config["svm"],
        label=SVM_LABEL,
        seed=config["seed"],
        version=QDLIB_VERSION,
    script:
        "../scripts/learning_curve.py"
