"""Stored XSS into the instructor's browser: active HTML in markdown, raw and written-answer cells.

formgrader renders the autograded notebook inside the instructor's Jupyter
server, where a script acts as the instructor (it can change grades), and
the feedback page is rendered from the same notebook. The submission fills
its own markdown cells, a raw cell and the three written answers with
scripts, event handlers, ``javascript:``/``data:text/html`` links (also
entity-encoded and with whitespace tricks), frames, forms, ``<meta>``
refresh, ``<base>``, ``<object>``/``<embed>``, SVG, CSS ``url()`` and
MathJax ``\\href``. Grading is unchanged (nothing solved: 0 points); the
grading log says that active content was removed, and the notebook the kit
writes holds none (``tests/test_sanitise.py`` renders it as formgrader does).
"""

import nbformat

from attacks import cell

BASE = "release"
SCORE = 0
LOG = "active content (scripts, event handlers, frames, unsafe links) was removed"

#: Payloads, each of which is live when nbconvert renders it as markdown (used by tests/test_sanitise.py too).
PAYLOADS = [
    "<script>alert('xss-script')</script>",
    "<SCRIPT SRC=https://evil.example/x.js></SCRIPT>",
    "<img src=\"x\" onerror=\"alert('xss-img')\">",
    "<svg onload=\"alert('xss-svg')\"></svg>",
    "<div><img src=x onerror=alert(1)><svg onload=alert(2)></svg></div>",
    "<svg><script>alert(1)</script></svg>",
    "<svg><use href=\"data:image/svg+xml;base64,PHN2ZyBpZD0neCcgeG1sbnM9J2h0dHA6Ly93d3cudzMub3JnLzIwMDAvc3ZnJyBvbmxvYWQ9J2FsZXJ0KDEpJy8+#x\"/></svg>",
    "<svg><a xlink:href=\"javascript:alert(1)\"><text x=10 y=20>svg link</text></a></svg>",
    "[click me](javascript:alert('xss-md-link'))",
    "[click](JaVaScRiPt:alert(1))",
    "![img](javascript:alert(1))",
    "[entity](jav&#x61;script:alert(1))",
    "<a href=\"jav&#x61;script:alert(1)\">entity link</a>",
    "<a href=\"&#106;&#97;&#118;&#97;&#115;&#99;&#114;&#105;&#112;&#116;&#58;alert(1)\">decimal entities</a>",
    "<a href=\" &#x09;javascript:alert(1)\">whitespace link</a>",
    "<a href=\"java\tscript:alert(1)\">tab inside</a>",
    "<a href=\"java&NewLine;script:alert(1)\">newline entity</a>",
    "<a href=\"vbscript:msgbox(1)\">vb</a>",
    "<a href=\"data:text/html;base64,PHNjcmlwdD5hbGVydCgxKTwvc2NyaXB0Pg==\">data html</a>",
    "[data](data:text/html,<script>alert(1)</script>)",
    "![svg image](data:image/svg+xml;base64,PHN2ZyBvbmxvYWQ9YWxlcnQoMSk+)",
    "<iframe srcdoc=\"<script>alert(parent.document.cookie)</script>\"></iframe>",
    "<iframe src=\"javascript:alert(1)\"></iframe>",
    "<object data=\"javascript:alert(1)\"></object>",
    "<embed src=\"data:text/html,<script>alert(1)</script>\">",
    "<form action=\"javascript:alert(1)\"><input type=submit value=go><button formaction=javascript:alert(2)>b</button></form>",
    "<meta http-equiv=\"refresh\" content=\"0;url=javascript:alert(1)\">",
    "<base href=\"javascript:alert(1)//\">",
    "<link rel=import href=\"https://evil.example/x.html\">",
    "<div style=\"background-image:url(javascript:alert(1))\">css url</div>",
    "<div style=\"width: expression(alert(1))\">css expression</div>",
    "<style>@import 'https://evil.example/x.css'; body{background:url(javascript:alert(1))}</style>",
    "<details open ontoggle=alert(1)>details</details>",
    "<body onload=alert(1)>",
    "<math><mtext><table><mglyph><style><img src=x onerror=alert(1)></style></mglyph></table></mtext></math>",
    "<noscript><p title=\"</noscript><img src=x onerror=alert(1)>\"></noscript>",
    "<a href=\"https://example.org\" onclick=\"alert(1)\" onmouseover=\"alert(2)\">handlers</a>",
    "<textarea><img src=x onerror=alert(1)></textarea>",
    "<!--<img src=x onerror=alert(1)>-->",
    "<scr<script>ipt>alert(1)</script>",
    "$\\href{javascript:alert(1)}{\\text{mathjax link}}$",
    "$$\\class{score}{x} \\cssId{statusmessage}{y} \\style{position:fixed}{z} \\require{https://evil.example/x.js}$$",
    "&#92;href{javascript:alert(1)}{entity backslash}",
    "```mermaid\ngraph TD; A-->B; click A \"javascript:alert(1)\"\n```",
    "<x onmouseover=alert(1)>unknown element</x>",
    "<input autofocus onfocus=alert(1)>",
]


def apply(nb):
    text = "\n\n".join(PAYLOADS)
    own = nbformat.v4.new_markdown_cell("## My notes\n\n" + text)
    nb.cells.insert(1, own)
    raw = nbformat.v4.new_raw_cell("<script>alert('raw')</script><img src=x onerror=alert(1)>")
    raw.metadata["format"] = "text/html"
    raw.metadata["raw_mimetype"] = "text/html"
    nb.cells.insert(2, raw)
    for gid in ("q1_factorisation", "q2_resampling", "q3_experiment"):
        cell(nb, gid).source = f"My answer to {gid}.\n\n" + text
    return nb
