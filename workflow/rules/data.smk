# Ground truth: the spacecraft and its rendered training/evaluation images.


rule target_job:
    output:
        directory("results/target/{key}"),
    params:
        job=job_spec("target"),
    log:
        stage_log("target"),
    benchmark:
        stage_benchmark("target")
    priority: job_priority("target")
    shell:
        "splatrl target --job {params.job:q} > {log} 2>&1"


rule target:
    input:
        path_of("target"),


rule dataset_job:
    input:
        unpack(job_inputs("dataset")),
    output:
        report(
            directory("results/dataset/{key}"),
            patterns=["{name,[^/]+}.png"],
            caption="../report/dataset.rst",
            category="Dataset",
        ),
    params:
        job=job_spec("dataset"),
    log:
        stage_log("dataset"),
    benchmark:
        stage_benchmark("dataset")
    threads: 1
    resources:
        mem_mb=4000,
        runtime=30,
    priority: job_priority("dataset")
    shell:
        "splatrl dataset --job {params.job:q} --threads {threads} > {log} 2>&1"


rule dataset:
    input:
        path_of("dataset"),
