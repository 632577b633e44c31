# Deterministic offline command parser (stages/task.py); vocabulary in conf/parser/vocabulary.
name: rules
