"""A study's results on disk: the contract (file, column and type names), the writers of
the CSV and Parquet ledgers, their record (``ledger.record.json``) and its verification,
and their readers (``ledger.read``; checked: ``ledger.checked``).

Imported by the simulator (``mission``) and the analysis (``analysis``) alike, so that
neither owns what both rely on. Its submodules load pandas and pyarrow only when a
ledger is written or read: ``ledger.contract`` needs only the standard library.
"""
