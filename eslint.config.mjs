// ESLint's flat config for the web player's own modules (src/dynsurf/deploy/web/js; never the
// vendored three.js): eslint's recommended rules plus a format check (@stylistic's rules,
// set to the code's style: 2-space indent, double quotes, semicolons, 120 columns).
// scripts/test.sh installs the pinned tools into the ignored .tools/node and runs
//   .tools/node/node_modules/.bin/eslint --config eslint.config.mjs src/dynsurf/deploy/web/js
// (docs/web.md "Lint"); the packages are resolved from there, not from a node_modules here.

import { createRequire } from "node:module";
import { pathToFileURL } from "node:url";

const tools = createRequire(new URL("./.tools/node/package.json", import.meta.url));
const load = async (name) => (await import(pathToFileURL(tools.resolve(name)).href)).default;
const js = await load("@eslint/js");
const stylistic = await load("@stylistic/eslint-plugin");

const browser = Object.fromEntries([
  "window", "document", "navigator", "performance", "requestAnimationFrame", "console",
  "fetch", "URL", "URLSearchParams",
].map((name) => [name, "readonly"]));

export default [
  { ignores: ["src/dynsurf/deploy/web/vendor/**"] },
  {
    files: ["src/dynsurf/deploy/web/js/**/*.js"],
    languageOptions: { ecmaVersion: 2022, sourceType: "module", globals: browser },
    linterOptions: { reportUnusedDisableDirectives: "error" },
    plugins: { "@stylistic": stylistic },
    rules: {
      ...js.configs.recommended.rules,
      "no-unused-vars": ["error", { args: "after-used", caughtErrors: "none" }],
      "prefer-const": "error",
      "no-var": "error",
      eqeqeq: ["error", "always"],
      "@stylistic/indent": ["error", 2, { SwitchCase: 1, flatTernaryExpressions: true,
        ignoredNodes: ["ConditionalExpression"] }],
      "@stylistic/quotes": ["error", "double", { avoidEscape: true, allowTemplateLiterals: true }],
      "@stylistic/semi": ["error", "always"],
      "@stylistic/max-len": ["error", { code: 120, ignoreUrls: true }],
      "@stylistic/comma-dangle": ["error", "always-multiline"],
      "@stylistic/no-trailing-spaces": "error",
      "@stylistic/eol-last": "error",
      "@stylistic/no-tabs": "error",
      "@stylistic/no-multiple-empty-lines": ["error", { max: 1, maxEOF: 0 }],
      "@stylistic/brace-style": ["error", "1tbs", { allowSingleLine: true }],
      "@stylistic/keyword-spacing": "error",
      "@stylistic/space-before-blocks": "error",
      "@stylistic/space-infix-ops": "error",
      "@stylistic/comma-spacing": "error",
      "@stylistic/object-curly-spacing": ["error", "always"],
      "@stylistic/array-bracket-spacing": ["error", "never"],
      "@stylistic/arrow-spacing": "error",
      "@stylistic/semi-spacing": "error",
      "@stylistic/key-spacing": "error",
      "@stylistic/space-in-parens": "error",
      "@stylistic/operator-linebreak": ["error", "before"],
    },
  },
];
