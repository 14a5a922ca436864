"""Hand coding of a trial's events: the label streams (`codes`), coder files in the replay page's
JSON or ELAN's .eaf (`files`), agreement between the automatic labels and coders (`agreement`),
and the replay page's coding view (`page`)."""
