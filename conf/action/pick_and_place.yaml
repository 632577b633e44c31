# Action type of the task tuple (paper §III-A); conditions the functional filter in select.
name: pick_and_place
