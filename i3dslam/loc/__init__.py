"""Place recognition against the offline map: network inputs, map database, recall."""
