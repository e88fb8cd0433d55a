# Evaluation: TSDF meshes and metrics per model (and the ground-truth floor), Table 1, the figures,
# and results/paper/, the published copy of the table and every paper figure.


rule mesh_job:
    input:
        unpack(job_inputs("mesh")),
    output:
        report(
            directory("results/mesh/{key}"),
            patterns=["{name,[^/]+}.png"],
            caption="../report/mesh.rst",
            category="Meshes",
        ),
    params:
        job=job_spec("mesh"),
    log:
        stage_log("mesh"),
    benchmark:
        stage_benchmark("mesh")
    threads: JOB_THREADS
    resources:
        mem_mb=4000,
        runtime=30,
    priority: job_priority("mesh")
    shell:
        "splatrl mesh --job {params.job:q} --threads {threads} > {log} 2>&1"


rule metrics_job:
    input:
        unpack(job_inputs("metrics")),
    output:
        report(
            directory("results/metrics/{key}"),
            patterns=["{name,[^/]+}.png"],
            caption="../report/metrics.rst",
            category="Metrics",
        ),
    params:
        job=job_spec("metrics"),
    log:
        stage_log("metrics"),
    benchmark:
        stage_benchmark("metrics")
    threads: 1
    resources:
        mem_mb=4000,
        runtime=20,
    priority: job_priority("metrics")
    shell:
        "splatrl metrics --job {params.job:q} --threads {threads} > {log} 2>&1"


rule table1_job:
    input:
        unpack(job_inputs("table1")),
    output:
        report(
            directory("results/table1/{key}"),
            patterns=["{name,[^/]+}.png", "{name,table1}.csv", "{name,capture_sets}.csv"],
            caption="../report/table1.rst",
            category="Table 1",
        ),
    params:
        job=job_spec("table1"),
    log:
        stage_log("table1"),
    benchmark:
        stage_benchmark("table1")
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    priority: job_priority("table1")
    shell:
        "splatrl table1 --job {params.job:q} --threads {threads} > {log} 2>&1"


rule figures_job:
    input:
        unpack(job_inputs("figures")),
    output:
        report(
            directory("results/figures/{key}"),
            patterns=["{name,[^/]+}.png"],
            caption="../report/figures.rst",
            category="Figures",
        ),
    params:
        job=job_spec("figures"),
    log:
        stage_log("figures"),
    benchmark:
        stage_benchmark("figures")
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    priority: job_priority("figures")
    shell:
        "splatrl figures --job {params.job:q} --threads {threads} > {log} 2>&1"


rule mesh:
    input:
        paths_of_stage("mesh"),


rule metrics:
    input:
        paths_of_stage("metrics"),


rule paper:
    input:
        table1=path_of("table1"),
        figures=path_of("figures"),
    output:
        directory("results/paper"),
    log:
        "results/logs/paper.log",
    shell:
        "splatrl publish {input.table1} {input.figures} --to {output} > {log} 2>&1"
