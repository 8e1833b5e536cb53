name: negative_probability
actors:
  crew:
    - name: Hab-1
      transitions:
        sleeping: {sleeping: 1.1, habitat: -0.1, eva: 0.0}
        habitat: {sleeping: 0.01, habitat: 0.98, eva: 0.01}
        eva: {sleeping: 0.0, habitat: 0.03, eva: 0.97}
