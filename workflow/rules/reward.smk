# Reconstruction-error reward: PSNR grid of a GS model and the Sun-conditioned SH model.


rule psnr_grid_job:
    input:
        unpack(job_inputs("psnr_grid")),
    output:
        directory("results/psnr_grid/{key}"),
    params:
        job=job_spec("psnr_grid"),
    log:
        stage_log("psnr_grid"),
    benchmark:
        stage_benchmark("psnr_grid")
    threads: JOB_THREADS
    resources:
        mem_mb=4000,
        runtime=60,
    priority: job_priority("psnr_grid")
    shell:
        "splatrl psnr_grid --job {params.job:q} --threads {threads} > {log} 2>&1"


rule psnr_grid:
    input:
        path_of("psnr_grid"),


rule reward_model_job:
    input:
        unpack(job_inputs("reward_model")),
    output:
        report(
            directory("results/reward_model/{key}"),
            patterns=["{name,[^/]+}.png"],
            caption="../report/reward_model.rst",
            category="Reward model",
        ),
    params:
        job=job_spec("reward_model"),
    log:
        stage_log("reward_model"),
    benchmark:
        stage_benchmark("reward_model")
    threads: JOB_THREADS
    resources:
        mem_mb=2000,
        runtime=30,
    priority: job_priority("reward_model")
    shell:
        "splatrl reward_model --job {params.job:q} --threads {threads} > {log} 2>&1"


rule reward_model:
    input:
        path_of("reward_model"),
