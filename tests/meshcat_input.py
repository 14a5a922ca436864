"""What Meshcat's page sends, injected without a browser (for tests of the systems that read it)."""


def press(meshcat, label: str) -> None:
    """What the browser sends when a bound key is pressed (or its control-panel button clicked):
    the msgpack map {"type": "button", "name": label}, encoded by hand (short strings only)."""

    def short(text: str) -> bytes:
        data = text.encode()
        assert len(data) < 32, "fixstr holds up to 31 bytes"
        return bytes([0xA0 | len(data)]) + data

    meshcat._InjectWebsocketMessage(bytes([0x82]) + short("type") + short("button")
                                    + short("name") + short(label))
