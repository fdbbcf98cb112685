"""Preference data for the scene evaluator (§III-D): anchor goals, guided generation, pair filters, judges.

`anchors` (K-means goals) -> `generate` (S guided joint futures per scene into a
`gendrive.train.preference_store.PreferenceStore`) -> `pairs` (drawn pairs, the discrepancy / collision /
off-road filters) -> `judging` (the pairs left over, labelled by a `judges.Judge`) -> `info` (counts and the
agreement between judges); `label_server` is the `human` judge, people labelling pairs on a web page.
`gendrive prefs ...` runs each stage.
"""
