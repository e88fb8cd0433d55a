# Gaussian splatting: the coarse model trained on the withheld-cone dataset.


rule coarse_gs_job:
    input:
        unpack(job_inputs("coarse_gs")),
    output:
        report(
            directory("results/coarse_gs/{key}"),
            patterns=["{name,[^/]+}.png"],
            caption="../report/coarse_gs.rst",
            category="Coarse GS",
        ),
    params:
        job=job_spec("coarse_gs"),
    log:
        stage_log("coarse_gs"),
    benchmark:
        stage_benchmark("coarse_gs")
    threads: JOB_THREADS
    resources:
        mem_mb=8000,
        runtime=120,
    priority: job_priority("coarse_gs")
    shell:
        "splatrl coarse_gs --job {params.job:q} --threads {threads} > {log} 2>&1"


rule coarse_gs:
    input:
        path_of("coarse_gs"),
