// The calib extension: starts `calib lsp` on stdio for .calib files.
const vscode = require("vscode");
const { LanguageClient } = require("vscode-languageclient/node");

let client;

function activate(context) {
  const command = vscode.workspace.getConfiguration("calib").get("server.path") || "calib";
  // No `transport` field: with `TransportKind.stdio` the client would append `--stdio`
  // (which `calib lsp` accepts, but does not need).
  const serverOptions = { command, args: ["lsp"] };
  const clientOptions = {
    documentSelector: [
      { scheme: "file", language: "calib" },
      { scheme: "untitled", language: "calib" },
    ],
  };
  client = new LanguageClient("calib", "calib language server", serverOptions, clientOptions);
  context.subscriptions.push(client);
  return client.start();
}

function deactivate() {
  return client ? client.stop() : undefined;
}

module.exports = { activate, deactivate };
