# The paper's figures (issue 6): results/figures/*.png, each in `snakemake --report`.
# Which designs, studies and chains a figure shows is derived from the config, so a config
# without an experimental design, without studies or without chains still runs: a figure
# with nothing to show is simply not a target (see figure_targets() in common.smk).

FIGURE_CATEGORY = "Figures"


rule fig1:
    """Gate layouts, stack cross-section, carrier potential and cuts (paper Fig. 1)."""
    input:
        design=expand(result("{design}/design.nc"), design=WINDOW_DESIGNS),
        unit=expand(result("{design}/unit_potentials.nc"), design=WINDOW_DESIGNS),
        trainset=expand(result("{design}/trainset.nc"), design=WINDOW_DESIGNS),
    output:
        report(
            result("figures/fig1.png"),
            caption="../report/fig1.rst",
            category=FIGURE_CATEGORY,
        ),
    log:
        logfile("figures/fig1.log"),
    benchmark:
        benchfile("figures/fig1.tsv")
    conda:
        "../envs/qdlib.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    params:
        names=WINDOW_DESIGNS,
        table_V=[tables(d).get("voltages_V") for d in WINDOW_DESIGNS],
        material=config["material"],
        label=SVM_LABEL,
        radius_nm=config["labels"]["radius_nm"],
        caption={
            "designs": ", ".join(WINDOW_DESIGNS),
            "layers": "; ".join(
                f"{la['name']} {la['thickness_nm']:g} nm (eps_r {la['eps_r']:g})"
                for la in config["heterostructure"]["layers"]
            ),
            "two_deg_depth_nm": config["heterostructure"]["two_deg_depth_nm"],
            "grid": config["grid"],
        },
        version=QDLIB_VERSION,
    script:
        "../scripts/fig_1.py"


rule fig2:
    """Accepted vs rejected potentials, SVM voltage maps and learning curve (paper Fig. 2)."""
    input:
        unpack(fig2_inputs),
    output:
        report(
            result("figures/fig2.png"),
            caption="../report/fig2.rst",
            category=FIGURE_CATEGORY,
        ),
    log:
        logfile("figures/fig2.log"),
    benchmark:
        benchfile("figures/fig2.tsv")
    conda:
        "../envs/qdlib.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    params:
        name=lambda wc: figure_svm_design(),
        svm=SVM_FIT,
        trainset=config["trainset"],
        label=SVM_LABEL,
        labels=config["labels"],
        material=config["material"],
        seed=config["seed"],
        version=QDLIB_VERSION,
    script:
        "../scripts/fig_2.py"


rule fig3:
    """U/|t| vs pitch and |t| vs barrier voltage (paper Fig. 3)."""
    input:
        pitch=expand(
            result("{design}/hubbard_vs_pitch.nc"),
            design=figure_table_designs("pitches_nm"),
        ),
        barrier=expand(
            result("{design}/hubbard_vs_barrier.nc"),
            design=figure_table_designs("barrier_V"),
        ),
    output:
        report(
            result("figures/fig3.png"),
            caption="../report/fig3.rst",
            category=FIGURE_CATEGORY,
        ),
    log:
        logfile("figures/fig3.log"),
    benchmark:
        benchfile("figures/fig3.tsv")
    conda:
        "../envs/qdlib.yaml"
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        pitch_designs=figure_table_designs("pitches_nm"),
        barrier_designs=figure_table_designs("barrier_V"),
        caption={
            "tables": {d: tables(d) for d in figure_table_designs("pitches_nm")},
            "hubbard": config["hubbard"],
        },
        version=QDLIB_VERSION,
    script:
        "../scripts/fig_3.py"


rule fig4a:
    """The BO loss against the plain log ratio (paper Fig. 4a)."""
    output:
        report(
            result("figures/fig4a.png"),
            caption="../report/fig4a.rst",
            category=FIGURE_CATEGORY,
        ),
    log:
        logfile("figures/fig4a.log"),
    benchmark:
        benchfile("figures/fig4a.tsv")
    conda:
        "../envs/qdlib.yaml"
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        version=QDLIB_VERSION,
    script:
        "../scripts/fig_4a.py"


rule fig5:
    """BO loss on a plunger-plunger plane and a GP refit along a barrier line (paper Fig. 5)."""
    input:
        unpack(fig5_inputs),
    output:
        report(
            result("figures/fig5.png"),
            caption="../report/fig5.rst",
            category=FIGURE_CATEGORY,
        ),
    log:
        logfile("figures/fig5.log"),
    benchmark:
        benchfile("figures/fig5.tsv")
    conda:
        "../envs/qdlib.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=60,
    params:
        name=lambda wc: figure_bo_designs()[0],
        study=lambda wc: figure_study(figure_bo_designs()[0]),
        t_target=lambda wc: figure_t_target(figure_bo_designs()[0]),
        bounds=config["trainset"]["bounds_V"],
        hubbard=config["hubbard"],
        material=config["material"],
        seed=config["seed"],
        # Loss evaluations: resolution^2 on the plane plus line_points on the line, each an
        # SVM call and, where accepted, one Hubbard solve (~0.05 s on the test grid).
        resolution=25,
        line_points=41,
        version=QDLIB_VERSION,
    script:
        "../scripts/fig_5.py"


rule fig6:
    """|t| vs iteration and the chosen potential with its levels, per design (paper Fig. 6)."""
    input:
        study=[figure_study_file(d) for d in figure_bo_designs()],
        unit=expand(result("{design}/unit_potentials.nc"), design=figure_bo_designs()),
        stacks=[stack_file(d) for d in figure_bo_designs() if pitch_knots(d)],
        design=expand(result("{design}/design.nc"), design=figure_bo_designs()),
    output:
        report(
            result("figures/fig6.png"),
            caption="../report/fig6.rst",
            category=FIGURE_CATEGORY,
        ),
    log:
        logfile("figures/fig6.log"),
    benchmark:
        benchfile("figures/fig6.tsv")
    conda:
        "../envs/qdlib.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    params:
        names=figure_bo_designs(),
        stacked=[d for d in figure_bo_designs() if pitch_knots(d)],
        studies=[figure_study(d) for d in figure_bo_designs()],
        t_targets=[figure_t_target(d) for d in figure_bo_designs()],
        bo=BO_SETTINGS,
        hubbard=config["hubbard"],
        material=config["material"],
        n_states=6,
        version=QDLIB_VERSION,
    script:
        "../scripts/fig_6.py"


rule fig8:
    """The iterative N-dot chain: |t_k| vs iteration per step and the final potential (Fig. 8)."""
    input:
        unpack(fig8_inputs),
    output:
        report(
            result("figures/fig8.png"),
            caption="../report/fig8.rst",
            category=FIGURE_CATEGORY,
        ),
    log:
        logfile("figures/fig8.log"),
    benchmark:
        benchfile("figures/fig8.tsv")
    conda:
        "../envs/qdlib.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    params:
        name=lambda wc: figure_chain(),
        chain=lambda wc: config["chains"][figure_chain()],
        bo=BO_SETTINGS,
        hubbard=config["hubbard"],
        material=config["material"],
        version=QDLIB_VERSION,
    script:
        "../scripts/fig_8.py"


rule fig_validation:
    """Pitch methods vs the re-solved geometry and LCHO vs grid eigenvectors (hubbard_validation)."""
    input:
        expand(
            result("{design}/hubbard_validation.nc"),
            design=figure_table_designs("validation_pitches_nm"),
        ),
    output:
        report(
            result("figures/validation.png"),
            caption="../report/validation.rst",
            category=FIGURE_CATEGORY,
        ),
    log:
        logfile("figures/validation.log"),
    benchmark:
        benchfile("figures/validation.tsv")
    conda:
        "../envs/qdlib.yaml"
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        names=figure_table_designs("validation_pitches_nm"),
        caption={
            "pitches": {
                d: tables(d)["validation_pitches_nm"]
                for d in figure_table_designs("validation_pitches_nm")
            },
            "hubbard": config["hubbard"],
        },
        version=QDLIB_VERSION,
    script:
        "../scripts/fig_validation.py"


rule fig_samplers:
    """Trials to target of every configured study, by sampler and mode."""
    input:
        figure_study_summaries(),
    output:
        report(
            result("figures/samplers.png"),
            caption="../report/samplers.rst",
            category=FIGURE_CATEGORY,
        ),
    log:
        logfile("figures/samplers.log"),
    benchmark:
        benchfile("figures/samplers.tsv")
    conda:
        "../envs/qdlib.yaml"
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        tolerance=config["bo"]["tolerance"],
        n_trials=config["bo"]["n_trials"],
        version=QDLIB_VERSION,
    script:
        "../scripts/fig_samplers.py"


rule fig_lattice:
    """An array's layout, potential and Hubbard model on its lattice (hubbard_lattice), and
    the model its first study tuned (first seed), if it has a study."""
    input:
        unpack(lattice_figure_study),
        design=result("{design}/design.nc"),
        unit=result("{design}/unit_potentials.nc"),
        table=result("{design}/hubbard_lattice.nc"),
    output:
        report(
            result("figures/lattice_{design}.png"),
            caption="../report/lattice.rst",
            category=FIGURE_CATEGORY,
        ),
    log:
        logfile("figures/lattice_{design}.log"),
    benchmark:
        benchfile("figures/lattice_{design}.tsv")
    conda:
        "../envs/qdlib.yaml"
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        material=config["material"],
        hubbard=lambda wc: design_hubbard(config, wc.design),
        version=QDLIB_VERSION,
    script:
        "../scripts/fig_lattice.py"


rule fig_manybody:
    """The device's many-body levels beside the card's, the extended and the effective
    model, a panel per pick (each design's figure study, and the chains)."""
    input:
        summaries=[path for _, path in manybody_figure_picks()],
    output:
        report(
            result("figures/manybody.png"),
            caption="../report/manybody.rst",
            category=FIGURE_CATEGORY,
        ),
    log:
        logfile("figures/manybody.log"),
    benchmark:
        benchfile("figures/manybody.tsv")
    conda:
        "../envs/qdlib.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    params:
        titles=[title for title, _ in manybody_figure_picks()],
        version=QDLIB_VERSION,
    script:
        "../scripts/fig_manybody.py"
