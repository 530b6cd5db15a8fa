"""``python -m wavetele``: the same as the ``wavetele`` command."""

import sys

from wavetele.cli import main

sys.exit(main())
