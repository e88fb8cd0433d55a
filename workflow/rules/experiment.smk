# The experiment: both policies (sMDP PPO), their 31-capture rollouts and the random control, the
# refined GS models and the second Splat-RL iteration. Each rule calls one `splatrl <stage>`.


rule train_policy_job:
    input:
        unpack(job_inputs("train_policy")),
    output:
        report(
            directory("results/train_policy/{key}"),
            patterns=["{name,[^/]+}.png"],
            caption="../report/train_policy.rst",
            category="Policies",
        ),
    params:
        job=job_spec("train_policy"),
    log:
        stage_log("train_policy"),
    benchmark:
        stage_benchmark("train_policy")
    threads: 1
    resources:
        mem_mb=3000,
        runtime=60,
    priority: job_priority("train_policy")
    shell:
        "splatrl train_policy --job {params.job:q} --threads {threads} > {log} 2>&1"


rule rollout_job:
    input:
        unpack(job_inputs("rollout")),
    output:
        directory("results/rollout/{key}"),
    params:
        job=job_spec("rollout"),
    log:
        stage_log("rollout"),
    benchmark:
        stage_benchmark("rollout")
    threads: 1
    resources:
        mem_mb=3000,
        runtime=20,
    priority: job_priority("rollout")
    shell:
        "splatrl rollout --job {params.job:q} --threads {threads} > {log} 2>&1"


rule control_job:
    input:
        unpack(job_inputs("control")),
    output:
        directory("results/control/{key}"),
    params:
        job=job_spec("control"),
    log:
        stage_log("control"),
    benchmark:
        stage_benchmark("control")
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    priority: job_priority("control")
    shell:
        "splatrl control --job {params.job:q} --threads {threads} > {log} 2>&1"


rule refine_job:
    input:
        unpack(job_inputs("refine")),
    output:
        report(
            directory("results/refine/{key}"),
            patterns=["{name,[^/]+}.png"],
            caption="../report/refine.rst",
            category="Refined GS",
        ),
    params:
        job=job_spec("refine"),
    log:
        stage_log("refine"),
    benchmark:
        stage_benchmark("refine")
    threads: JOB_THREADS
    resources:
        mem_mb=8000,
        runtime=120,
    priority: job_priority("refine")
    shell:
        "splatrl refine --job {params.job:q} --threads {threads} > {log} 2>&1"


rule train_policy:
    input:
        paths_of_stage("train_policy"),


rule rollout:
    input:
        paths_of_stage("rollout"),


rule control:
    input:
        paths_of_stage("control"),


rule refine:
    input:
        paths_of_stage("refine"),
