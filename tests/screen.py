"""What a terminal shows of a program in a pseudo-terminal: pexpect's output fed into a
terminal emulator (pyte), so that a test reads the screen a user sees (a bar redrawn in
place, of which the raw bytes hold only the characters that changed)."""

from __future__ import annotations

import re
import time

import pexpect
import pyte


class Screen:
    """The screen of ``child`` (a pexpect.spawn with these dimensions, its environment
    without PROMPT_TOOLKIT_NO_CPR): also the text of every byte it wrote, escape sequences
    removed, in :attr:`text`."""

    def __init__(self, child: pexpect.spawn, rows: int = 40, cols: int = 160):
        self.child = child
        self.screen = pyte.Screen(cols, rows)
        # a terminal answers the cursor-position report (prompt_toolkit asks it to learn
        # the rows below the prompt; the bottom bar is drawn only once it knows them)
        self.screen.write_process_input = child.send
        self.stream = pyte.Stream(self.screen)
        self.raw: list[str] = []
        child.logfile_read = self

    def write(self, data: str) -> None:  # pexpect's logfile_read
        self.raw.append(data)
        self.stream.feed(data)

    def flush(self) -> None:
        pass

    @property
    def text(self) -> str:
        return re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", "".join(self.raw))

    def lines(self) -> list[str]:
        return [line.rstrip() for line in self.screen.display]

    def wait_for(self, pattern: str, timeout: float, accept=lambda m: True) -> re.Match:
        """The first match of ``pattern`` on a line of the screen that ``accept`` takes,
        reading the child's output meanwhile (and pressing no key); AssertionError with
        the screen after ``timeout`` [s]."""
        end = time.monotonic() + timeout
        rx = re.compile(pattern)
        while True:
            for line in self.lines():
                m = rx.search(line)
                if m and accept(m):
                    return m
            if time.monotonic() > end:
                raise AssertionError(f"{pattern!r} not on the screen:\n" + "\n".join(self.lines()))
            self.child.expect([pexpect.TIMEOUT, pexpect.EOF], timeout=0.1)
