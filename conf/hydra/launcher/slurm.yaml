# @package hydra.launcher
# A GraspSense sweep on a SLURM cluster through hydra-submitit-launcher (its `submitit_slurm`,
# with these defaults for our jobs; the same launcher runs locally as `submitit_local`):
#
#   python run.py -m hydra/launcher=slurm hydra.launcher.partition=<partition> \
#       artifacts.root=/shared/graspsense/artifacts object=paper_cup,plastic_cup,glass_goblet ...
#
# Every job must see one artifact root on a shared file system (the store's flock then makes
# racing jobs build each artifact once) and must import `stages` (an `pip install -e .` venv on
# the shared file system; `setup` below activates it).
defaults:
  - submitit_slurm

timeout_min: 60            # the slowest job: a cold candidates stage (K=50) + grip, on 2 cores
cpus_per_task: 2           # torch and MuJoCo threads of one job (the project's 2-core budget)
mem_gb: 8                  # peak resident memory of a job is ~2-3 GB (torch + MuJoCo + meshes)
tasks_per_node: 1
nodes: 1
array_parallelism: 32      # jobs of one sweep running at once
setup:                     # commands sbatch runs before the job: the project's venv
  - source ${oc.env:GRASPSENSE_VENV,.venv}/bin/activate
