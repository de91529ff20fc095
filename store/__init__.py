"""Recording (MCAP), record schemas, SQLite index and integrity of trials.

    from sufia.store.store import Store

    store = Store.open(path, create=True)
    header = TrialHeader(trial_id=store.new_trial_id(), ...)
    with store.recorder(header, {"scene.xml": mjcf_bytes, "prompt.md": template_bytes}) as rec:
        rec.emit(record)                 # any record of sufia.store.records; rec is a RecordSink
        summary = rec.finish(outcome)    # a TrialOutcome; leaving by an exception records "interrupted"
    store.trials(task="needle_lift")     # -> list[TrialSummary]
    store.read_trial(trial_id)           # -> TrialFile: header, attachments, records in emission order

Nothing is re-exported here: sufia.store.records is imported by the simulator and the planner,
which must not pay for importing SQLAlchemy, mcap and rosbags.
"""
