clips:
  - file: builtin:default_walk
    name: 'walk [default]'
    weight: 1
