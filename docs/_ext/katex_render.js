// Renders a batch of formulas with KaTeX for docs/_ext/blindgrasp_docs.py, while the site is built.
// node katex_render.js KATEX_JS < [[latex, display], ...]  ->  [{"html": ...} | {"error": ...}, ...]
const katex = require(process.argv[2]);
const chunks = [];
process.stdin.on("data", (chunk) => chunks.push(chunk));
process.stdin.on("end", () => {
  const formulas = JSON.parse(Buffer.concat(chunks).toString("utf8"));
  const out = formulas.map(([latex, display]) => {
    try {
      return { html: katex.renderToString(latex, { displayMode: display, throwOnError: true, strict: "error" }) };
    } catch (err) {
      return { error: String(err.message || err) };
    }
  });
  process.stdout.write(JSON.stringify(out));
});
