rule design:
    """Gate masks, layer stack and grid of one design."""
    input:
        unpack(design_files),
    output:
        result("{design}/design.nc"),
    log:
        logfile("{design}/design.log"),
    benchmark:
        benchfile("{design}/design.tsv")
    conda:
        "../envs/qdlib.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    params:
        spec=lambda wc: geometry_spec(DESIGN_SPECS[wc.design]),
        grid=config["grid"],
        poisson_refine=config["poisson"]["lateral_refine"],
        heterostructure=config["heterostructure"],
        version=QDLIB_VERSION,
    script:
        "../scripts/design.py"
