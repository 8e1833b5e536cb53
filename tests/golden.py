"""Golden ledger hashes: the regression values the engines must keep reproducing.

Kept apart from the tests that check them so that a change to a hash is a change
to this file alone, visible in review as exactly that.
"""

# Regression values: sha256 of LedgerFormatter().rows(run_engine(...).columns). Until issue 11
# they were those of the code at commit 407201d, before any task-mode/drift/schedule/
# light-time code existed (checked against a `git archive` of that commit). Issue 11
# keyed each policy's random stream by its label instead of its position, which moved
# the rows of `random` (the only randomised policy in these cases) and so the three
# whole-ledger hashes; the other policies' rows did not move: BASELINE_POLICY_SHA256
# keeps their hashes as the code before that change computed them.
BASELINE_SHA256 = {
    ("small", 0): "fcb19b59862fc9263a4450943b3953858638ae51b0ee945799f00db13b81d1d6",
    ("small", 1): "66dbb8ef1d93ef5028b7a5992f9825bc861aaa2952848c0ba2a43c7e75708fd5",
    ("mixed", 0): "9dad7ac5247870d532351f31e37e322268cbc5f0e4bdea43c7e77ecd9a056e58",
}
BASELINE_POLICY_SHA256 = {
    ("small", 0, "uninformed_static"): (
        "afa3eca4e810947456f3cedd8342df218d8556d495aac551d046bb329139a627"
    ),
    ("small", 0, "informed_static"): (
        "bffb0f557dffed01a4cae2915a4a1595f41c72664f86d6bf3f2a3b41f8cf8545"
    ),
    ("small", 1, "uninformed_static"): (
        "994017dc3ab339ea1cb02fb01c20370f1a2cf7cd3e75a8b3c3df6929745145e1"
    ),
    ("small", 1, "informed_static"): (
        "cd97a2a88c699b849ae3e38262b49c71f3155c4223e16bdb951bdda565e0a3df"
    ),
    ("mixed", 0, "linucb_hybrid"): (
        "971214f68265bdd3b714a05a87d038a519c514e51c475f0f517934b9151485b2"
    ),
    ("mixed", 0, "klempucb"): "877c7eb41674a08b0cf2d2e6a78a7b26afae2d346dfca48723d8dad407a739bb",
}
