"""The viewing wing: what a user looks at after the fact - a model's predictions files and their
Foxglove layouts (``predictions``), and replaying archives and predictions over the Foxglove
WebSocket protocol (``replay``)."""
