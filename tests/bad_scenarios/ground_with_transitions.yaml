name: ground_with_transitions
actors:
  crew: [Hab-1]
  ground:
    - Earth-1
    - name: Earth-2
      phase_hours: -2
