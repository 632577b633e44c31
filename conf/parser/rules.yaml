# Deterministic offline command parser (stages/command_parser.py): phrase matching on the shared
# vocabulary in conf/parser/vocabulary/default.yaml.
defaults:
  - vocabulary: default
  - _self_

name: rules
