name: probability_range
actors: {crew: 1}
subtasks:
  - name: navigate
    failure_probability: 1.5
