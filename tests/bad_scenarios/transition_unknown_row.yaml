name: transition_unknown_row
actors: {crew: 1}
crew:
  transitions:
    sleeping: {sleeping: 0.99, habitat: 0.01, eva: 0.0}
    habitat: {sleeping: 0.01, habitat: 0.98, eva: 0.01}
    eva: {sleeping: 0.0, habitat: 0.03, eva: 0.97}
    garage: {sleeping: 1.0, habitat: 0.0, eva: 0.0}
