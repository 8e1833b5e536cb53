name: row_sum
actors: {crew: 1}
crew:
  transitions:
    sleeping: {sleeping: 0.99, habitat: 0.01, eva: 0.0}
    habitat: {sleeping: 0.5, habitat: 0.4, eva: 0.05}
    eva: {sleeping: 0.0, habitat: 0.03, eva: 0.97}
