#!/usr/bin/env python
"""GraspSense: plan a grasp and a grip force for the Shadow Hand on a fragile object.

    python run.py                                   # built-in default object, whole pipeline
    python run.py object=glass_goblet mode=firmly
    python run.py command="gently hand over the wine glass"
    python run.py -m object=paper_cup,plastic_cup,glass_goblet mode=gently,default,firmly

The stages and their order: stages/pipeline.py. The configuration: conf/ (see README).
"""

import sys
from pathlib import Path

import hydra

from stages import cli

CONF_DIR = Path(__file__).resolve().parent / "conf"
cli.register_resolvers()


@hydra.main(version_base="1.3", config_path="conf", config_name="config")
def main(cfg):
    return cli.run_job(cfg)


if __name__ == "__main__":
    cli.exit_on_bad_overrides(sys.argv[1:], CONF_DIR)
    main()
