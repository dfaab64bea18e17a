# The paper's own results (its Tables 3-6), shipped beside the configs of the runs they belong to, for
# `viewsel experiments` to set ours beside. Distances in metres. Columns, as in the paper:
#   pick:  C(V), d(G(s),v1), d(G(s),v2)
#   place: C(V), d(G(s),v1), d(G(s),v2), d(obj,v1), d(obj,v2), AvgVis(V)
# Rows are keyed by the run (the config's name) and, for the case study, the target.
columns:
  pick: [coverage, d_envelope_v1, d_envelope_v2]
  place: [coverage, d_envelope_v1, d_envelope_v2, d_object_v1, d_object_v2, avg_visibility]
tables:
  - number: 3
    title: Summary of distance and coverage/visibility (the case study)
    rows:
      - {run: case_study, target: T1, pick: [1.00, 1.74, 2.32], place: [0.998, 2.36, 3.56, 3.19, 3.52, 0.76]}
      - {run: case_study, target: T2, pick: [1.00, 1.75, 2.69], place: [0.999, 2.29, 3.51, 3.28, 3.18, 0.70]}
      - {run: case_study, target: T3, pick: [1.00, 1.97, 2.47], place: [1.00, 2.89, 3.29, 3.09, 3.39, 0.80]}
  - number: 4
    title: Space constraints experiment results
    note: >-
      The paper orders Se-1 and Se-2 two ways: this table gives Se-1 a place coverage of 0.986 and Se-2 0.995,
      its text ("coverage drops further to 0.995 and 0.986") the other way round. The table's values are used.
    rows:
      - {run: Sp-1, target: T1, pick: [1.00, 1.99, 2.37], place: [1.00, 3.34, 3.61, 2.68, 2.72, 0.86]}
      - {run: Sp-2, target: T1, pick: [1.00, 1.69, 2.45], place: [1.00, 3.20, 3.53, 2.75, 3.26, 0.73]}
      - {run: Sp-3, target: T1, pick: [1.00, 1.92, 2.46], place: [0.998, 3.29, 4.12, 2.66, 3.47, 0.91]}
      - {run: Se-1, target: T1, pick: [1.00, 2.07, 2.51], place: [0.986, 2.23, 3.28, 2.46, 2.99, 0.80]}
      - {run: Se-2, target: T1, pick: [1.00, 1.75, 2.57], place: [0.995, 2.82, 3.11, 3.73, 4.23, 0.76]}
  - number: 5
    title: Material positioning experiment results
    note: P-1 is Sp-2's layout, and the paper's two rows are identical.
    rows:
      - {run: P-1, target: T1, pick: [1.00, 1.69, 2.45], place: [1.00, 3.20, 3.53, 2.75, 3.26, 0.73]}
      - {run: P-2, target: T1, pick: [1.00, 2.02, 2.51], place: [1.00, 3.15, 3.35, 3.39, 3.38, 0.72]}
      - {run: P-3, target: T1, pick: [1.00, 1.79, 2.41], place: [1.00, 2.59, 3.32, 2.59, 3.46, 0.74]}
  - number: 6
    title: Environmental complexity experiment results
    rows:
      - {run: L-1, target: T1, pick: [1.00, 2.28, 2.09], place: [1.00, 2.79, 3.32, 2.11, 2.70, 0.86]}
      - {run: L-2, target: T1, pick: [1.00, 2.08, 2.17], place: [0.996, 2.78, 3.57, 2.31, 2.72, 0.81]}
