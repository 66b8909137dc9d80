mavis_test(pipeline_engine_test SOURCES engine_test.cc config_test.cc batch_test.cc code_identity_test.cc DEPS mavis_pipeline)
# Both double as the `mavis stage-run` their cluster's job scripts call (stage_job.h): stand-ins
# for the Slurm commands, and a real one-node Slurm (scripts/slurm-local; needs root).
mavis_test(pipeline_slurm_test SOURCES slurm_test.cc DEPS mavis_pipeline TIMEOUT 120)
mavis_test(pipeline_slurm_cluster_test SOURCES slurm_cluster_test.cc DEPS mavis_pipeline LABELS slurm TIMEOUT 300)
# The report's figures against stand-in stage results (report_inputs.h); expat checks the SVG.
find_package(EXPAT REQUIRED)
mavis_test(pipeline_report_test SOURCES figures_test.cc DEPS mavis_pipeline EXPAT::EXPAT)
