"""Recording (MCAP), reading back, SQLite index and integrity of trials.

    from sufia.store.store import Store

    store = Store.open(path, create=True)
    header = TrialHeader(trial_id=store.new_trial_id(), ...)
    with store.recorder(header, {"scene.xml": mjcf_bytes, "prompt.md": template_bytes}) as rec:
        rec.emit(record)                 # any record of sufia.records; rec is a RecordSink
        summary = rec.finish(outcome)    # a TrialOutcome; leaving by an exception records "interrupted"
    store.trials(task="needle_lift")     # -> list[TrialSummary]
    store.read_trial(trial_id)           # -> TrialFile: header, attachments, records in emission order

The records themselves live in the leaf package sufia.records (store/records.py re-exports
them for one release). Nothing is re-exported here, so importing a store module costs only what it uses.
"""
