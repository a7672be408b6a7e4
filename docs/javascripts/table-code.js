// cartpole-mj docs: code in table cells (commands, ids) wraps only at its spaces, never inside an
// option such as `--swingup` (browsers break after a hyphen). Each space-separated token is wrapped in
// a no-wrap span; the text, and so what a reader copies, is unchanged. docs/guide/docs.md.
function keepTableCodeTokens() {
  document.querySelectorAll(".md-typeset table td code").forEach((code) => {
    if (code.dataset.tokens || code.children.length) return;
    const parts = code.textContent.split(/( +)/);
    code.textContent = "";
    parts.forEach((part) => {
      if (/^ +$/.test(part) || part === "") {
        code.appendChild(document.createTextNode(part));
      } else {
        const span = document.createElement("span");
        span.style.whiteSpace = "nowrap";
        span.textContent = part;
        code.appendChild(span);
      }
    });
    code.dataset.tokens = "1";
  });
}
if (typeof document$ !== "undefined") {
  document$.subscribe(keepTableCodeTokens);  // Material's page-load observable
} else {
  document.addEventListener("DOMContentLoaded", keepTableCodeTokens);
}
