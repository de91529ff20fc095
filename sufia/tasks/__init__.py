"""Tasks: the four SuFIA surgical sub-tasks, one module each, and the task contract.

- ``base``        the ``Task`` contract and the ``sufia.tasks`` plugin registry (``get_task``, ``task_names``)
- ``needle_lift``, ``needle_handover``, ``vessel_dilation``, ``shunt_insertion``  the tasks; each owns
  its instruction, success criteria, checker, expert and reference plan
- ``needles``, ``needle_scene``  the needle variants N1-N5 and what the two needle tasks share
- ``plan_text``   the conversation as reference plans read it, and the pieces of their answers
- ``run``         what ``sufia sim solve`` / ``render`` / ``tasks`` do
"""
