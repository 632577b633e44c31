"""GraspSense stages: one module per pipeline stage (order in stages/pipeline.py) plus the workflow
core (workflow.py, store.py) and the command line (cli.py, task.py)."""
