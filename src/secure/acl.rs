//! The Zenoh accounts of a race and the router's access-control list (`access_control` in
//! `server.json5`): who may send what under `pitwall/<race>/`.
//!
//! Zenoh's ACL filters messages per remote session, matched to a subject by the name it
//! authenticated with: its user name (`--auth password`, Zenoh's user/password) or the common
//! name of its client certificate (`--auth certificate`, mutual TLS). An account has the same
//! name, and exactly the same rules, either way; only the subject's field differs
//! (`usernames` or `cert_common_names`). The list is default-deny: a message of a type and key
//! no rule allows is dropped by the router before any application sees it. Only what clients
//! send (`ingress`) is narrowed per account; what the router sends them (`egress`) is allowed
//! for the whole race, since it only ever carries what a client was allowed to ask for.
//!
//! | account | may send |
//! | --- | --- |
//! | `car-<car>` | `put` on `car/<car>/cmd` and `car/<car>/plan`; the token `agents/<car>`; queries `info`, `standings`, `join/<car>`; subscriptions to `tick`, `events`, `standings`, `car/*/plan`, `car/*/scan` |
//! | `viewer` | the same queries (less `join`) and subscriptions, and a liveliness subscription or query on `agents/*`; nothing it could publish |
//!
//! The server's own session is inside the router: no rule applies to it.

use serde_json::{json, Value};

use super::Auth;
use crate::proto::{keys, CarId, RaceId};

/// The name of the account that drives `car`: its Zenoh user name, or its certificate's
/// common name.
pub fn car_user(car: &CarId) -> String {
    format!("car-{car}")
}

/// The name of the read-only account (user name, or certificate common name).
pub const VIEWER_USER: &str = "viewer";

/// Every message type Zenoh's ACL knows, for the egress rule.
const ALL_MESSAGES: [&str; 9] = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
];

fn rule(id: &str, messages: &[&str], flow: &str, key_exprs: &[String]) -> Value {
    json!({
        "id": id,
        "messages": messages,
        "flows": [flow],
        "key_exprs": key_exprs,
        "permission": "allow",
    })
}

/// A subject: the sessions that authenticated as account `name`, by `auth`'s means.
fn subject(name: &str, auth: Auth) -> Value {
    let field = match auth {
        Auth::Password => "usernames",
        Auth::Certificate => "cert_common_names",
    };
    json!({ "id": name, field: [name] })
}

/// The `access_control` section for `race` and its `cars`, its subjects named as `auth`
/// authenticates them.
pub fn access_control(race: &RaceId, cars: &[CarId], auth: Auth) -> Value {
    let race_all = keys::race_all(race);
    let watched = [
        keys::tick(race),
        keys::events(race),
        keys::standings(race),
        keys::plan_all(race),
        keys::scan_all(race),
    ];
    let asked = [keys::info(race), keys::standings(race)];
    let mut rules = vec![
        rule("egress", &ALL_MESSAGES, "egress", &[race_all]),
        rule("watch", &["declare_subscriber"], "ingress", &watched),
        rule("ask", &["query"], "ingress", &asked),
        rule(
            "presence",
            &["declare_liveliness_subscriber", "liveliness_query"],
            "ingress",
            &[keys::agents_all(race)],
        ),
    ];
    let mut subjects = vec![subject(VIEWER_USER, auth)];
    let mut everyone = vec![VIEWER_USER.to_owned()];
    let mut policies = Vec::new();
    for car in cars {
        let user = car_user(car);
        // Its commands and plans only: `car/<car>/scan` is the server's to publish.
        let own = [keys::cmd(race, car), keys::plan(race, car)];
        let (drive, token, join) =
            (format!("drive-{car}"), format!("token-{car}"), format!("join-{car}"));
        rules.push(rule(&drive, &["put"], "ingress", &own));
        rules.push(rule(&token, &["liveliness_token"], "ingress", &[keys::agent_token(race, car)]));
        rules.push(rule(&join, &["query"], "ingress", &[keys::join(race, car)]));
        subjects.push(subject(&user, auth));
        policies.push(json!({ "id": user, "rules": [drive, token, join], "subjects": [user] }));
        everyone.push(user);
    }
    policies.insert(
        0,
        json!({ "id": "everyone", "rules": ["egress", "watch", "ask"], "subjects": everyone }),
    );
    policies.insert(1, json!({ "id": "viewer", "rules": ["presence"], "subjects": [VIEWER_USER] }));
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_car_account_may_put_only_under_its_own_car() {
        let race = RaceId::new("r").unwrap();
        let cars = [CarId::new("a").unwrap(), CarId::new("b").unwrap()];
        let acl = access_control(&race, &cars, Auth::Password);
        assert_eq!(acl["default_permission"], "deny");
        let rules = acl["rules"].as_array().unwrap();
        let puts: Vec<&Value> = rules
            .iter()
            .filter(|r| r["flows"] == json!(["ingress"]))
            .filter(|r| r["messages"].as_array().unwrap().iter().any(|m| m == "put"))
            .collect();
        assert_eq!(puts.len(), 2);
        assert_eq!(puts[0]["key_exprs"], json!(["pitwall/r/car/a/cmd", "pitwall/r/car/a/plan"]));
        let policy = |id: &str| {
            acl["policies"].as_array().unwrap().iter().find(|p| p["id"] == id).unwrap().clone()
        };
        assert_eq!(policy("car-a")["rules"], json!(["drive-a", "token-a", "join-a"]));
        assert_eq!(policy("car-a")["subjects"], json!(["car-a"]));
        assert_eq!(policy("everyone")["subjects"], json!(["viewer", "car-a", "car-b"]));
        // The viewer's rules send nothing but subscriptions and queries.
        for id in ["watch", "ask", "presence"] {
            let r = rules.iter().find(|r| r["id"] == id).unwrap();
            for m in r["messages"].as_array().unwrap() {
                assert!(!["put", "delete", "liveliness_token", "declare_queryable", "reply"]
                    .contains(&m.as_str().unwrap()));
            }
        }
        // Zenoh accepts it.
        let text = json!({ "access_control": acl }).to_string();
        zenoh::Config::from_json5(&text).unwrap();
    }

    #[test]
    fn with_certificates_the_same_rules_name_subjects_by_common_name() {
        let race = RaceId::new("r").unwrap();
        let cars = [CarId::new("a").unwrap(), CarId::new("b").unwrap()];
        let by_password = access_control(&race, &cars, Auth::Password);
        let by_cert = access_control(&race, &cars, Auth::Certificate);
        for part in ["enabled", "default_permission", "rules", "policies"] {
            assert_eq!(by_cert[part], by_password[part], "{part}");
        }
        let subjects = by_cert["subjects"].as_array().unwrap();
        let want = [("viewer", "viewer"), ("car-a", "car-a"), ("car-b", "car-b")];
        assert_eq!(subjects.len(), want.len());
        for (s, (id, cn)) in subjects.iter().zip(want) {
            assert_eq!(s, &json!({ "id": id, "cert_common_names": [cn] }));
        }
        let text = json!({ "access_control": by_cert }).to_string();
        zenoh::Config::from_json5(&text).unwrap();
    }
}
